/* Newton's method for xi = phi^-1(z) from a guess, by the stopping rule of
 * flatdisc.scheme.tolerances (the Python inverse follows the same rule):
 * converged when |phi(x) - z|_inf <= ${TOL} (1 + |z|_inf), at most ${MAXITER} iterations;
 * D phi singular (not finite, or 1-norm condition number > ${COND_MAX}) is an error;
 * backtracking line search, ${HALVINGS} halvings, sufficient decrease (1 - ${ARMIJO} t);
 * no descent step: converged if within ${STALL} tol, an error otherwise;
 * then up to ${POLISH} polishing steps with the LU of the last iteration, each kept only
 * if it lowers the residual. */

${LU}

/* Up to ${POLISH} Newton steps x <- x - D phi^-1 (phi(x) - z) from a converged iterate with
 * the factors of the last iteration (or of D phi(x) where the guess converged at once),
 * each kept only if it lowers the residual: x polished to rounding, without drift. */
static void newton_polish(double x[], double r[], double norm, const double z[], double LU[], int piv[], int have_lu)
{
    enum { N = ${N} };
    double dx[N], trial[N], tr[N];
    if (!have_lu) {
        if (!(norm > 0.0)) return;
        flatdisc_phi_jacobian(x, LU);
        if (!all_finite(LU, N * N) || !lu_factor(LU, piv)) return;
    }
    for (int k = 0; k < ${POLISH} && norm > 0.0; ++k) {
        for (int i = 0; i < N; ++i) dx[i] = r[i];
        lu_apply(LU, piv, dx);
        for (int i = 0; i < N; ++i) trial[i] = x[i] - dx[i];
        flatdisc_phi(trial, tr);
        for (int i = 0; i < N; ++i) tr[i] -= z[i];
        const double tn = max_abs(tr, N);
        if (!(tn < norm)) return;
        for (int i = 0; i < N; ++i) { x[i] = trial[i]; r[i] = tr[i]; }
        norm = tn;
    }
}

int flatdisc_phi_inverse(const double z[], const double guess[], double xi[])
{
    enum { N = ${N} };
    double x[N], r[N], LU[N * N], dx[N], trial[N], tr[N];
    int piv[N], have_lu = 0;
    if (guess == NULL) return FLATDISC_ERR_NO_GUESS;
    const double scale = 1.0 + max_abs(z, N);
    for (int i = 0; i < N; ++i) x[i] = guess[i];
    flatdisc_phi(x, r);
    for (int i = 0; i < N; ++i) r[i] -= z[i];
    double norm = max_abs(r, N);
    for (int it = 0; it < ${MAXITER}; ++it) {
        if (norm <= ${TOL} * scale) {
            newton_polish(x, r, norm, z, LU, piv, have_lu);
            for (int i = 0; i < N; ++i) xi[i] = x[i];
            return FLATDISC_OK;
        }
        flatdisc_phi_jacobian(x, LU);
        if (!all_finite(LU, N * N) || !all_finite(r, N)) return FLATDISC_ERR_NEWTON_SINGULAR;
        if (!lu_factor(LU, piv)) return FLATDISC_ERR_NEWTON_SINGULAR;
        have_lu = 1;
        for (int i = 0; i < N; ++i) dx[i] = r[i];
        lu_apply(LU, piv, dx);
        double t = 1.0;
        int accepted = 0;
        for (int ls = 0; ls < ${HALVINGS}; ++ls) {
            for (int i = 0; i < N; ++i) trial[i] = x[i] - t * dx[i];
            flatdisc_phi(trial, tr);
            for (int i = 0; i < N; ++i) tr[i] -= z[i];
            const double tn = max_abs(tr, N);
            if (isfinite(tn) && tn < (1.0 - ${ARMIJO} * t) * norm) {
                for (int i = 0; i < N; ++i) { x[i] = trial[i]; r[i] = tr[i]; }
                norm = tn;
                accepted = 1;
                break;
            }
            t /= 2.0;
        }
        if (!accepted) {
            /* no descent step: converged only within ${STALL} tol */
            if (!(norm <= ${TOL} * scale * ${STALL})) return FLATDISC_ERR_NEWTON;
            newton_polish(x, r, norm, z, LU, piv, have_lu);
            for (int i = 0; i < N; ++i) xi[i] = x[i];
            return FLATDISC_OK;
        }
    }
    return FLATDISC_ERR_NEWTON;
}
