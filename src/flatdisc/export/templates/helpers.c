static double max_abs(const double a[], int k)
{
    double out = 0.0;
    for (int i = 0; i < k; ++i) {
        const double x = fabs(a[i]);
        if (!(x <= out)) out = x; /* propagates NaN */
    }
    return out;
}

static int all_finite(const double a[], int k)
{
    for (int i = 0; i < k; ++i)
        if (!isfinite(a[i])) return 0;
    return 1;
}
