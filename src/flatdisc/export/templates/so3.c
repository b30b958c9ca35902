/* SO(3) blocks: R as 9 doubles, row-major (R11, R12, R13, R21, ..., R33). */

/* out = R cay(s), cay(s) = I + 2 (S + S^2) / (1 + s.s), S = hat(s): a rotation for every s */
static void so3_cayley_mul(const double R[9], const double s[3], double out[9])
{
    const double S[9] = {0.0, -s[2], s[1], s[2], 0.0, -s[0], -s[1], s[0], 0.0};
    const double den = 1.0 + (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
    double C[9];
    for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) {
            const double s2 = S[3 * a] * S[b] + S[3 * a + 1] * S[3 + b] + S[3 * a + 2] * S[6 + b];
            C[3 * a + b] = (a == b ? 1.0 : 0.0) + 2.0 * (S[3 * a + b] + s2) / den;
        }
    for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b)
            out[3 * a + b] = R[3 * a] * C[b] + R[3 * a + 1] * C[3 + b] + R[3 * a + 2] * C[6 + b];
}

/* R <- its orthogonal polar factor (the nearest rotation) by Newton's iteration
 * R <- (R + R^-T) / 2 (R^-T = cof(R) / det R); 0 where det R <= 0 or R is not finite
 * (no rotation is near it), 1 otherwise. */
static int so3_project(double R[9])
{
    for (int it = 0; it < 100; ++it) {
        const double c[9] = {
            R[4] * R[8] - R[5] * R[7], R[5] * R[6] - R[3] * R[8], R[3] * R[7] - R[4] * R[6],
            R[2] * R[7] - R[1] * R[8], R[0] * R[8] - R[2] * R[6], R[1] * R[6] - R[0] * R[7],
            R[1] * R[5] - R[2] * R[4], R[2] * R[3] - R[0] * R[5], R[0] * R[4] - R[1] * R[3]};
        const double det = R[0] * c[0] + R[1] * c[1] + R[2] * c[2];
        if (!(det > 0.0) || !isfinite(det)) return 0;
        double change = 0.0;
        for (int i = 0; i < 9; ++i) {
            const double next = 0.5 * (R[i] + c[i] / det);
            const double d = fabs(next - R[i]);
            if (d > change) change = d;
            R[i] = next;
        }
        if (!(change > 1e-15)) break;
    }
    return all_finite(R, 9);
}
