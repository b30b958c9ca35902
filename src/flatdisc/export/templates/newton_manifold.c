/* Newton's method for xi = phi^-1(z) on the state manifold M, from a guess, by the
 * stopping rule of flatdisc.scheme.tolerances (the Python inverse follows the same rule):
 * the guess is first projected onto M; each iteration solves the square system
 * (D phi(x) T(x)) d = phi(x) - z in the ${NZ} tangent coordinates of T(x) (tangent_basis) and
 * steps by the retraction x <- x (+) (-t d) (manifold_retract: R cay(-t d/2) on SO(3), normalisation
 * on a sphere, x - t d elsewhere), so every iterate lies on M to rounding;
 * converged when |phi(x) - z|_inf <= ${TOL} (1 + |z|_inf), at most ${MAXITER} iterations;
 * D phi T singular (not finite, or 1-norm condition number > ${COND_MAX}) is an error;
 * backtracking line search, ${HALVINGS} halvings, sufficient decrease (1 - ${ARMIJO} t);
 * no descent step: converged if within ${STALL} tol, an error otherwise;
 * then up to ${POLISH} polishing steps with the LU of the last iteration, each kept only
 * if it lowers the residual. */

${LU}

/* J T: D phi(x) (${NZ} x ${NXI}) times the tangent basis T(x) (${NXI} x ${NZ}), row-major */
static void tangent_jacobian(const double x[], double JT[])
{
    enum { NZ = ${NZ}, NXI = ${NXI} };
    double J[NZ * NXI], T[NXI * NZ];
    flatdisc_phi_jacobian(x, J);
    tangent_basis(x, T);
    for (int i = 0; i < NZ; ++i)
        for (int j = 0; j < NZ; ++j) {
            double s = 0.0;
            for (int k = 0; k < NXI; ++k) s += J[i * NXI + k] * T[k * NZ + j];
            JT[i * NZ + j] = s;
        }
}

/* Up to ${POLISH} Newton steps x <- x (+) (-(D phi T)^-1 (phi(x) - z)) from a converged
 * iterate with the factors of the last iteration (or of D phi T at x where the guess
 * converged at once), each kept only if it lowers the residual. */
static void newton_polish(double x[], double r[], double norm, const double z[], double LU[], int piv[], int have_lu)
{
    enum { NZ = ${NZ}, NXI = ${NXI} };
    double dx[NZ], trial[NXI], tr[NZ];
    if (!have_lu) {
        if (!(norm > 0.0)) return;
        tangent_jacobian(x, LU);
        if (!all_finite(LU, NZ * NZ) || !lu_factor(LU, piv)) return;
    }
    for (int k = 0; k < ${POLISH} && norm > 0.0; ++k) {
        for (int i = 0; i < NZ; ++i) dx[i] = r[i];
        lu_apply(LU, piv, dx);
        manifold_retract(x, dx, 1.0, trial);
        flatdisc_phi(trial, tr);
        for (int i = 0; i < NZ; ++i) tr[i] -= z[i];
        const double tn = max_abs(tr, NZ);
        if (!(tn < norm)) return;
        for (int i = 0; i < NXI; ++i) x[i] = trial[i];
        for (int i = 0; i < NZ; ++i) r[i] = tr[i];
        norm = tn;
    }
}

int flatdisc_phi_inverse(const double z[], const double guess[], double xi[])
{
    enum { NZ = ${NZ}, NXI = ${NXI} };
    double x[NXI], r[NZ], LU[NZ * NZ], dx[NZ], trial[NXI], tr[NZ];
    int piv[NZ], have_lu = 0;
    if (guess == NULL) return FLATDISC_ERR_NO_GUESS;
    const double scale = 1.0 + max_abs(z, NZ);
    for (int i = 0; i < NXI; ++i) x[i] = guess[i];
    if (!manifold_project(x)) return FLATDISC_ERR_NO_GUESS;
    flatdisc_phi(x, r);
    for (int i = 0; i < NZ; ++i) r[i] -= z[i];
    double norm = max_abs(r, NZ);
    for (int it = 0; it < ${MAXITER}; ++it) {
        if (norm <= ${TOL} * scale) {
            newton_polish(x, r, norm, z, LU, piv, have_lu);
            for (int i = 0; i < NXI; ++i) xi[i] = x[i];
            return FLATDISC_OK;
        }
        tangent_jacobian(x, LU);
        if (!all_finite(LU, NZ * NZ) || !all_finite(r, NZ)) return FLATDISC_ERR_NEWTON_SINGULAR;
        if (!lu_factor(LU, piv)) return FLATDISC_ERR_NEWTON_SINGULAR;
        have_lu = 1;
        for (int i = 0; i < NZ; ++i) dx[i] = r[i];
        lu_apply(LU, piv, dx);
        double t = 1.0;
        int accepted = 0;
        for (int ls = 0; ls < ${HALVINGS}; ++ls) {
            manifold_retract(x, dx, t, trial);
            flatdisc_phi(trial, tr);
            for (int i = 0; i < NZ; ++i) tr[i] -= z[i];
            const double tn = max_abs(tr, NZ);
            if (isfinite(tn) && tn < (1.0 - ${ARMIJO} * t) * norm) {
                for (int i = 0; i < NXI; ++i) x[i] = trial[i];
                for (int i = 0; i < NZ; ++i) r[i] = tr[i];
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
            for (int i = 0; i < NXI; ++i) xi[i] = x[i];
            return FLATDISC_OK;
        }
    }
    return FLATDISC_ERR_NEWTON;
}
