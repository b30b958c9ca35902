/* b <- J^-1 b with the factors of lu_factor */
static void lu_apply(const double LU[], const int piv[], double b[])
{
    enum { N = ${N} };
    for (int k = 0; k < N; ++k) { const double t = b[k]; b[k] = b[piv[k]]; b[piv[k]] = t; }
    for (int i = 0; i < N; ++i) for (int j = 0; j < i; ++j) b[i] -= LU[i * N + j] * b[j];
    for (int i = N - 1; i >= 0; --i) {
        for (int j = i + 1; j < N; ++j) b[i] -= LU[i * N + j] * b[j];
        b[i] /= LU[i * N + i];
    }
}

/* LU with partial pivoting of the row-major N x N matrix J, in place; returns 0 if J is
 * singular or its 1-norm condition number exceeds ${COND_MAX}. */
static int lu_factor(double J[], int piv[])
{
    enum { N = ${N} };
    double norm1 = 0.0;
    for (int j = 0; j < N; ++j) {
        double col = 0.0;
        for (int i = 0; i < N; ++i) col += fabs(J[i * N + j]);
        if (col > norm1) norm1 = col;
    }
    for (int k = 0; k < N; ++k) {
        int p = k;
        for (int i = k + 1; i < N; ++i)
            if (fabs(J[i * N + k]) > fabs(J[p * N + k])) p = i;
        piv[k] = p;
        if (!(J[p * N + k] != 0.0)) return 0;
        if (p != k)
            for (int j = 0; j < N; ++j) {
                const double t = J[k * N + j]; J[k * N + j] = J[p * N + j]; J[p * N + j] = t;
            }
        for (int i = k + 1; i < N; ++i) {
            const double f = J[i * N + k] / J[k * N + k];
            J[i * N + k] = f;
            for (int j = k + 1; j < N; ++j) J[i * N + j] -= f * J[k * N + j];
        }
    }
    /* 1-norm of the inverse, column by column */
    double inv1 = 0.0;
    for (int c = 0; c < N; ++c) {
        double e[N];
        for (int i = 0; i < N; ++i) e[i] = 0.0;
        e[c] = 1.0;
        lu_apply(J, piv, e);
        double col = 0.0;
        for (int i = 0; i < N; ++i) col += fabs(e[i]);
        if (col > inv1) inv1 = col;
    }
    return norm1 * inv1 <= ${COND_MAX};
}
