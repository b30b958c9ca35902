/* Sphere blocks: q in R^k (k <= 4) with |q| = 1. */

/* T (k x (k-1), row-major): an orthonormal basis of q-perp, the columns 2..k of the
 * Householder reflection I - 2 w w^T taking e1 to -sign(q1) q/|q| */
static void sphere_basis(const double q[], int k, double T[])
{
    double w[4], n = 0.0, m = 0.0;
    for (int i = 0; i < k; ++i) n += q[i] * q[i];
    n = sqrt(n);
    for (int i = 0; i < k; ++i) w[i] = q[i] / n;
    w[0] += w[0] >= 0.0 ? 1.0 : -1.0;
    for (int i = 0; i < k; ++i) m += w[i] * w[i];
    m = sqrt(m);
    for (int i = 0; i < k; ++i) w[i] /= m;
    for (int i = 0; i < k; ++i)
        for (int j = 1; j < k; ++j) T[i * (k - 1) + (j - 1)] = (i == j ? 1.0 : 0.0) - 2.0 * w[i] * w[j];
}

/* out = (q + T(q) eta) / |q + T(q) eta|: a unit vector for every eta */
static void sphere_retract(const double q[], int k, const double eta[], double out[])
{
    double T[12], p[4], n = 0.0;
    sphere_basis(q, k, T);
    for (int i = 0; i < k; ++i) {
        double s = 0.0;
        for (int j = 0; j < k - 1; ++j) s += T[i * (k - 1) + j] * eta[j];
        p[i] = q[i] + s;
        n += p[i] * p[i];
    }
    n = sqrt(n);
    for (int i = 0; i < k; ++i) out[i] = p[i] / n;
}

/* q <- q / |q| */
static void sphere_project(double q[], int k)
{
    double n = 0.0;
    for (int i = 0; i < k; ++i) n += q[i] * q[i];
    n = sqrt(n);
    for (int i = 0; i < k; ++i) q[i] /= n;
}
