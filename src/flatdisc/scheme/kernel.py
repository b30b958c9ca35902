"""The fused, generated step of the lifted scheme for one pair (A_h, B_h):

    z = Φ(ξ);  w = A_h z + B_h v;  ξ⁺ = Φ⁻¹(w) (closed form);  ok = guards ∧ Φ(ξ⁺) ≈ w

as one straight-line function (CSE'd) for NumPy batches and for single float points.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..lazy_import import sympy as sp
from .codegen import PRINTERS, Program, compile_functions, straight_line
from .tolerances import (
    ARMIJO,
    COND_MAX,
    DENOMINATOR_MIN,
    LINE_SEARCH_HALVINGS,
    POLISH_STEPS,
    ROUND_TRIP_TOL,
    STALL_FACTOR,
)

if TYPE_CHECKING:
    from .coordinates import Coordinates


def linear_text(M: np.ndarray, N: np.ndarray, z: Sequence[str], v: Sequence[str]) -> list[str]:
    """Rows of M z + N v as sums of products with exact float literals (zeros skipped)."""
    rows = []
    for i in range(M.shape[0]):
        terms = []
        for coef, name in [*zip(M[i], z, strict=True), *zip(N[i], v, strict=True)]:
            if coef == 0.0:
                continue
            terms.append(name if coef == 1.0 else f"{float(coef)!r}*{name}")
        rows.append(" + ".join(terms) if terms else "0.0")
    return rows


def _scalar_call(fn, xi, v, n: int, m: int):
    """``fn(*xi, *v)`` of a generated scalar kernel for one point given as float64 arrays of
    shapes (n,), (m,); None for anything else or where the floats cannot evaluate it (a
    domain error, a division by zero): the caller then takes the batched path."""
    if not (
        isinstance(xi, np.ndarray)
        and isinstance(v, np.ndarray)
        and xi.shape == (n,)
        and v.shape == (m,)
        and xi.dtype == np.float64
        and v.dtype == np.float64
    ):
        return None
    try:
        return fn(*xi.tolist(), *v.tolist())
    except (ValueError, ZeroDivisionError, OverflowError, TypeError):
        return None


class StepKernel:
    """One generated function for a step of the lifted scheme (CSE'd, straight-line):

        z = Φ(ξ);  w = A_h z + B_h v;  ξ⁺ = Φ⁻¹(w) (closed form);  ok = guards ∧ Φ(ξ⁺) ≈ w

    compiled for NumPy (a batch, no Python loop over it) and for floats (one point). The
    acceptance test is that of :class:`PhiInverse` (discriminants ≥ 0, |denominators| >
    :data:`~.tolerances.DENOMINATOR_MIN`, round trip ‖Φ(ξ⁺) − w‖∞ ≤
    :data:`~.tolerances.ROUND_TRIP_TOL`·(1 + ‖w‖∞)); samples it rejects are recomputed by
    :class:`PhiInverse` for their codes. With a Newton inverse z ↦ w is fused, and the
    whole Newton step is :attr:`newton` (a :class:`NewtonKernel`, None where it cannot be
    built).
    """

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    def __init__(self, coords: Coordinates, A_h: np.ndarray, B_h: np.ndarray, v: Sequence[sp.Symbol]) -> None:
        xi, v = list(coords.xi), list(v)
        n, m = len(xi), len(v)
        phi = list(coords.phi_fn.exprs)
        nz = len(phi)  # < n on a manifold: ξ holds ambient coordinates
        self.n, self.m, self.nz = n, m, nz
        self.closed = coords.inverse.closed_form is not None
        prog = Program("flatdisc_step", [*xi, *v])
        zs = [sp.Symbol(f"_z{i}") for i in range(nz)]
        ws = [sp.Symbol(f"_w{i}") for i in range(nz)]
        for i in range(nz):
            prog.local(zs[i], f"_z{i}")
            prog.local(ws[i], f"_w{i}")
        prog.assign(zs, phi)
        zn, vn = [f"_z{i}" for i in range(nz)], [prog.name_of(s) for s in v]
        lin = [f"_w{i} = {row}" for i, row in enumerate(linear_text(A_h, B_h, zn, vn))]
        prog.text(lin, lin)
        wn = [f"_w{i}" for i in range(nz)]
        self._linear = prog.compile("numpy", wn)
        self._linear_point = prog.compile("math", wn)
        self.newton: NewtonKernel | None = None
        if not self.closed:
            if not coords.space.is_euclidean:  # Newton on a manifold: PhiInverse's retracted iteration
                return
            try:
                self.newton = NewtonKernel(coords, np.asarray(A_h, dtype=float), np.asarray(B_h, dtype=float))
            except Exception:  # no fused Newton kernel (e.g. DΦ singular at the reference points):
                self.newton = None  # the step takes PhiInverse's Newton iteration
            return
        cf = coords.inverse.closed_form
        to_w = dict(zip(coords.z_syms, ws, strict=True))
        ss = [sp.Symbol(f"_s{i}") for i in range(n)]
        gs = [sp.Symbol(f"_g{j}") for j in range(len(cf.guards))]
        rs = [sp.Symbol(f"_r{i}") for i in range(nz)]
        for group, name in ((ss, "_s"), (gs, "_g"), (rs, "_r")):
            for i, sym in enumerate(group):
                prog.local(sym, f"{name}{i}")
        prog.assign([*ss, *gs], [e.xreplace(to_w) for e in (*cf.numeric, *(g.expr for g in cf.guards))])
        prog.assign(rs, [e.xreplace(dict(zip(xi, ss, strict=True))) for e in phi])
        np_tests, py_tests = [], []
        for j, g in enumerate(cf.guards):
            if g.kind == "nonnegative":
                np_tests.append(f"(_g{j} >= 0.0)")
                py_tests.append(f"(_g{j} >= 0.0)")
            else:
                np_tests.append(f"(numpy.abs(_g{j}) > {DENOMINATOR_MIN!r})")
                py_tests.append(f"(abs(_g{j}) > {DENOMINATOR_MIN!r})")

        def nested_max(items: list[str]) -> str:
            out = items[0]
            for it in items[1:]:
                out = f"numpy.maximum({out}, {it})"
            return out

        np_lines = [
            f"_scale = 1.0 + {nested_max([f'numpy.abs(_w{i})' for i in range(nz)])}",
            f"_res = {nested_max([f'numpy.abs(_r{i} - _w{i})' for i in range(nz)])}",
            "_ok = " + " & ".join([*np_tests, f"(_res <= {ROUND_TRIP_TOL!r}*_scale)"]),
        ]
        py_lines = [
            f"_tol = {ROUND_TRIP_TOL!r}*(1.0 + max({', '.join(f'abs(_w{i})' for i in range(nz))}))",
            "_ok = " + " and ".join([*py_tests, *(f"(abs(_r{i} - _w{i}) <= _tol)" for i in range(nz))]),
        ]
        prog.text(np_lines, py_lines)
        outs = [*(f"_s{i}" for i in range(n)), "_ok"]
        self._batch = prog.compile("numpy", outs)
        self._point = prog.compile("math", outs)
        self.source = self._batch.source

    @staticmethod
    def _columns(a: np.ndarray, k: int, what: str) -> list[np.ndarray]:
        if a.shape[-1:] != (k,):
            raise InputError(f"step: {what} with last axis {a.shape[-1:]} where {k} was expected")
        return [a[..., j] for j in range(k)]

    def point(self, xi, v) -> np.ndarray | None:
        """ξ⁺ at one point (1-D float arrays), or None if it is rejected or cannot be
        evaluated with floats (the caller then takes the batched path)."""
        out = _scalar_call(self._point, xi, v, self.n, self.m)
        if out is None or out[-1] is not True:
            return None
        return np.array(out[:-1], dtype=float)

    def _evaluate(self, fn, xi: np.ndarray, v: np.ndarray) -> tuple[tuple[int, ...], list]:
        """(batch shape, the output columns) of a generated batch function at (ξ, v)."""
        xi = np.asarray(xi, dtype=float)
        v = np.asarray(v, dtype=float)
        cols = self._columns(xi, self.n, "ξ") + self._columns(v, self.m, "v")
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            return np.broadcast_shapes(xi.shape[:-1], v.shape[:-1]), list(fn(*cols))

    def _stacked(self, batch: tuple[int, ...], columns: list) -> np.ndarray:
        out = np.empty(batch + (len(columns),))
        for j, col in enumerate(columns):
            out[..., j] = col
        return out

    def batch(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ξ⁺, ok) for a batch; rejected samples hold whatever the formulas gave."""
        batch, (*sol, ok) = self._evaluate(self._batch, xi, v)
        return self._stacked(batch, sol), np.array(np.broadcast_to(ok, batch), dtype=bool)

    def linear_point(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray | None:
        """w = A_h Φ(ξ) + B_h v at one point on floats, or None (then :meth:`linear`)."""
        if not (xi.shape == (self.n,) and v.shape == (self.m,) and xi.dtype == v.dtype == np.float64):
            return None
        try:
            return np.array(self._linear_point(*xi.tolist(), *v.tolist()), dtype=float)
        except (ValueError, ZeroDivisionError, OverflowError, TypeError):
            return None

    def linear(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """w = A_h Φ(ξ) + B_h v for a batch (or one point)."""
        return self._stacked(*self._evaluate(self._linear, xi, v))


# ---- the fused Newton step -------------------------------------------------------------
COND_SAFE = COND_MAX * 1e-4
"""The fused Newton kernel decides only where its κ₁(DΦ) ≤ this (10⁴ below the rule's
:data:`~.tolerances.COND_MAX`, far beyond the rounding of its elimination); anything else
goes to :class:`PhiInverse`, which decides by the rule itself."""


PIVOT_MIN = 1e-6


class _Elimination:
    """Straight-line Gauss–Jordan inversion of an n×n matrix with a known sparsity
    pattern and a static pivot sequence, chosen once, numerically, at a reference matrix
    J₀ by a threshold Markowitz rule (the sparsest pivot within 10× of its column's
    largest entry). The row operations E give E J = P, a permutation with P[r, c] = 1 for
    each pivot (r, c), so J⁻¹ = Pᵀ E: row c of J⁻¹ is row r of E. Structural zeros are
    skipped; the lines are plain arithmetic, the same for NumPy columns and for floats. A
    small pivot shows as a large (or non-finite) κ₁, which the callers refuse
    (:data:`COND_SAFE`), and the callers also refuse a pivot below :data:`PIVOT_MIN` times
    the 1-norm of its column of J (the static order met a near-zero pivot there, where
    partial pivoting would have swapped rows).

    ``pattern`` maps (i, j) to the name of the entry J[i, j] (structural nonzeros only);
    :attr:`inverse` maps (i, j) to the name of (J⁻¹)[i, j] (its structural nonzeros).
    """

    def __init__(self, pattern: dict[tuple[int, int], str], J0: np.ndarray, n: int) -> None:
        M: dict[tuple[int, int], str] = dict(pattern)
        E: dict[tuple[int, int], str] = {(i, i): "1.0" for i in range(n)}
        V = np.array(J0, dtype=float)
        lines: list[str] = []
        count = 0

        def fresh() -> str:
            nonlocal count
            count += 1
            return f"_e{count}"

        def update(D: dict[tuple[int, int], str], i: int, k: int, f: str, rk: str) -> None:
            name, old = fresh(), D.get((i, k))
            lines.append(f"{name} = {old} - {f}*{rk}" if old else f"{name} = -{f}*{rk}")
            D[(i, k)] = name

        free = set(range(n))  # columns not yet pivoted
        done: set[int] = set()  # rows pivoted
        pivots: list[tuple[int, int]] = []
        checks: list[tuple[str, int]] = []
        for _ in range(n):
            best = None
            for c in sorted(free):
                col = [r for r in range(n) if r not in done and (r, c) in M]
                big = max((abs(V[r, c]) for r in col), default=0.0)
                if not big > 0.0:
                    continue
                nc = sum(1 for r in range(n) if (r, c) in M)
                for r in col:
                    if abs(V[r, c]) >= 0.1 * big:
                        nr = sum(1 for k in free if (r, k) in M)
                        key = ((nr - 1) * (nc - 1), -abs(V[r, c]), r, c)
                        if best is None or key < best:
                            best = key
            if best is None:
                raise ValueError("singular reference Jacobian")
            r, c = best[2], best[3]
            piv = fresh()
            checks.append((M[(r, c)], c))
            lines.append(f"{piv} = 1.0/{M.pop((r, c))}")
            pv = V[r, c]
            left = [k for k in sorted(free) if k != c and (r, k) in M]
            right = [k for k in range(n) if (r, k) in E]
            for k in left:
                name = fresh()
                lines.append(f"{name} = {M[(r, k)]}*{piv}")
                M[(r, k)] = name
                V[r, k] /= pv
            for k in right:
                name = fresh()
                lines.append(f"{name} = {piv}" if E[(r, k)] == "1.0" else f"{name} = {E[(r, k)]}*{piv}")
                E[(r, k)] = name
            for i in range(n):
                if i == r or (i, c) not in M:
                    continue
                f, fv = M.pop((i, c)), V[i, c]
                for k in left:
                    update(M, i, k, f, M[(r, k)])
                    V[i, k] -= fv * V[r, k]
                for k in right:
                    update(E, i, k, f, E[(r, k)])
            free.discard(c)
            done.add(r)
            pivots.append((r, c))
        self.lines = lines
        self.pivots = checks  # (the name of each pivot, its column of J)
        self.inverse = {(c, k): E[(r, k)] for r, c in pivots for k in range(n) if (r, k) in E}


def _max_text(items: Sequence[str], backend: str) -> str:
    """max of the items: ``max(…)`` on floats, nested ``numpy.maximum`` (which propagates
    NaN) on columns."""
    if len(items) == 1:
        return items[0]
    if backend == "math":
        return f"max({', '.join(items)})"
    out = items[0]
    for it in items[1:]:
        out = f"numpy.maximum({out}, {it})"
    return out


def _sum_text(terms: Sequence[str]) -> str:
    return " + ".join(terms) if terms else "0.0"


class NewtonKernel:
    """The fused Newton step of the lifted scheme for one pair (A_h, B_h) and a Newton Φ⁻¹:

        z = Φ(ξ);  w = A_h z + B_h v;  ξ⁺ = Φ⁻¹(w) by damped Newton from the guess ξ

    with the rule of :mod:`flatdisc.scheme.tolerances` (tolerance, Armijo line search,
    stall acceptance, polishing), generated once: Φ and DΦ as one straight-line block
    with common subexpressions shared (the part Φ needs runs at every trial point, the
    rest only where DΦ is needed at an accepted iterate), DΦ⁻¹ by a straight-line sparse
    Gauss–Jordan elimination (:class:`_Elimination`), and κ₁(DΦ) = ‖DΦ‖₁‖DΦ⁻¹‖₁ from its
    entries. One point runs as one generated float function (the whole iteration, no
    NumPy call); a batch runs the same iteration on NumPy columns with a per-sample mask.

    The kernel decides only the samples that converge with κ₁ ≤ :data:`COND_SAFE` at
    every iterate and without a domain error or a non-finite value; it rejects all
    others (None for a point, ``ok`` False in a batch), and the caller solves those with
    :class:`~flatdisc.scheme.inverse.PhiInverse`, which gives them their codes. Results
    of accepted samples equal PhiInverse's to rounding (the elimination and the order of
    the sums of DΦ⁻¹r differ from LAPACK's).
    """

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    chunk = 8192  # samples per batched iteration (independent samples: results do not depend on it)

    def __init__(self, coords: Coordinates, A_h: np.ndarray, B_h: np.ndarray) -> None:
        inv = coords.inverse
        n, m = coords.n, B_h.shape[1]
        self.n, self.m = n, m
        P = [sp.Symbol(f"_p{i}") for i in range(n)]
        sub = dict(zip(coords.xi, P, strict=True))
        phi = [(e if isinstance(e, sp.Basic) else sp.Number(e)).xreplace(sub) for e in coords.phi_fn.exprs]
        jac = [(e if isinstance(e, sp.Basic) else sp.Number(e)).xreplace(sub) for e in coords.jac_fn.exprs]
        if len(jac) != n * n or not all(e.free_symbols <= set(P) for e in (*phi, *jac)):
            raise ValueError("Φ or DΦ depends on symbols other than ξ")
        nz = [k for k, e in enumerate(jac) if e != 0]
        repl, outs = straight_line([*phi, *(jac[k] for k in nz)], sp.numbered_symbols("_t"))
        need = set().union(*(e.free_symbols for e in outs[:n]))
        for sym, e in reversed(repl):
            if sym in need:
                need |= e.free_symbols
        # the temporaries of Φ's part that DΦ's part reads: carried from a trial point
        # to the direction at that point in the batched iteration (no recomputation)
        used = set().union(*(e.free_symbols for _, e in repl if _ not in need), *(e.free_symbols for e in outs[n:]))
        carry = [str(s) for s, _ in repl if s in need and s in used]
        self._ncarry = len(carry)
        J0 = self._reference_jacobian(coords)
        elim = _Elimination({(k // n, k % n): f"_j{k}" for k in nz}, J0, n)
        qn = sorted(elim.inverse)
        q = {ij: f"_q{ij[0]}_{ij[1]}" for ij in qn}
        self._nq = len(qn)
        tol, maxiter = float(inv.tol), int(inv.maxiter)
        avail = {str(x) for x in P} | set(carry) | {str(t) for t, _ in repl if t not in need}
        jkey = self._abs_keys(repl, dict(zip(nz, outs[n:], strict=True)), avail)
        keys = list(dict.fromkeys(jkey.values()))  # |DΦ entries| computed once per distinct key

        def blocks(backend: str) -> tuple[list[str], list[str], list[str]]:
            pr = PRINTERS[backend]({"fully_qualified_modules": True, "inline": True, "allow_unknown_functions": False})
            phi_l = [f"{s} = {pr.doprint(e)}" for s, e in repl if s in need]
            phi_l += [f"_f{i} = {pr.doprint(outs[i])}" for i in range(n)]
            jac_l = [f"{s} = {pr.doprint(e)}" for s, e in repl if s not in need]
            jac_l += [f"_j{k} = {pr.doprint(e)}" for k, e in zip(nz, outs[n:], strict=True)]
            absf = "abs" if backend == "math" else "numpy.abs"
            aj = {k: f"_aa{keys.index(jkey[k])}" if k in jkey else f"{absf}(_j{k})" for k in nz}
            cj = [_sum_text([aj[i * n + j] for i in range(n) if i * n + j in aj]) for j in range(n)]
            cq = [_sum_text([f"{absf}({q[(i, j)]})" for i in range(n) if (i, j) in q]) for j in range(n)]
            apiv = {f"_j{k}": a for k, a in aj.items()}
            inv_l = list(elim.lines) + [f"{q[ij]} = {elim.inverse[ij]}" for ij in qn]
            inv_l += [f"_aa{u} = {absf}({key})" for u, key in enumerate(keys)]
            first = {c: j for j, c in reversed(list(enumerate(cj)))}  # equal column sums: computed once
            inv_l += [f"_cj{j} = {c}" if first[c] == j else f"_cj{j} = _cj{first[c]}" for j, c in enumerate(cj)]
            inv_l += [f"_cq{j} = {c}" for j, c in enumerate(cq)]
            join = " and " if backend == "math" else " & "
            inv_l += [
                "_pok = "
                + join.join(f"({apiv.get(pv, f'{absf}({pv})')} >= {PIVOT_MIN!r}*_cj{c})" for pv, c in elim.pivots),
                f"_chk = {_sum_text([f'_cj{j}' for j in range(n)] + [f'_cq{j}' for j in range(n)])}",
                f"_kappa = ({_max_text([f'_cj{j}' for j in range(n)], backend)})"
                f"*({_max_text([f'_cq{j}' for j in range(n)], backend)})",
            ]
            return phi_l, jac_l, inv_l

        def direction(r: str, d: str) -> list[str]:
            return [f"{d}{i} = {_sum_text([f'{q[(i, k)]}*{r}{k}' for k in range(n) if (i, k) in q])}" for i in range(n)]

        a = [f"_a{i}" for i in range(n)]
        b = [f"_b{j}" for j in range(m)]
        lin = linear_text(A_h, B_h, [f"_f{i}" for i in range(n)], b)
        safe = repr(COND_SAFE)

        # -- one point: the whole iteration in one float function ----------------------
        phi_l, jac_l, inv_l = blocks("math")
        X = ", ".join(f"_x{i}" for i in range(n))
        Pn = ", ".join(f"_p{i}" for i in range(n))
        R = ", ".join(f"_r{i}" for i in range(n))
        S = ", ".join(f"_s{i}" for i in range(n))

        def ind(lines: list[str], k: int) -> list[str]:
            return [" " * (4 * k) + ln for ln in lines]

        def residual(target: str) -> list[str]:
            return [
                *(f"{target}{i} = _f{i} - _w{i}" for i in range(n)),
                f"_tn = {_max_text([f'abs({target}{i})' for i in range(n)], 'math')}",
                f"_fin = {_sum_text([f'{target}{i}' for i in range(n)])}",
            ]

        one = ", " if n == 1 else ""
        src = [f"def _newton_point({', '.join(a + b)}):"]
        src += ind([f"{Pn}{one} = {', '.join(a)}{one}", *phi_l], 1)
        src += ind([f"_w{i} = {row}" for i, row in enumerate(lin)], 1)
        src += ind(
            [
                f"_tol = {tol!r}*(1.0 + {_max_text([f'abs(_w{i})' for i in range(n)], 'math')})",
                *residual("_r"),
                "if not _fin - _fin == 0.0:",
                "    return None",
                "_norm = _tn",
                f"{X}{one} = {Pn}{one}",
                "_have = False",
                f"for _it in range({maxiter}):",
                "    if _norm <= _tol:",
                "        break",
                *ind(jac_l + inv_l, 1),
                f"    if not (_chk - _chk == 0.0 and _kappa <= {safe} and _pok):",
                "        return None",
                "    _have = True",
                *ind(direction("_r", "_d"), 1),
                "    _t = 1.0",
                f"    for _ls in range({LINE_SEARCH_HALVINGS}):",
                *ind([f"_p{i} = _x{i} - _t*_d{i}" for i in range(n)], 2),
                *ind(phi_l, 2),
                *ind(residual("_s"), 2),
                "        if not _fin - _fin == 0.0:",
                "            return None",
                f"        if _tn < (1 - {ARMIJO!r}*_t)*_norm:",
                f"            {X}{one} = {Pn}{one}",
                f"            {R}{one} = {S}{one}",
                "            _norm = _tn",
                "            break",
                "        _t /= 2",
                "    else:",
                f"        if not _norm <= _tol*{STALL_FACTOR!r}:",
                "            return None",
                "        break",
                "else:",
                "    return None",
                "if not _have and _norm > 0.0:",
                *ind(jac_l + inv_l, 1),
                f"    if not (_chk - _chk == 0.0 and _kappa <= {safe} and _pok):",
                "        return None",
                "    _have = True",
                "if _have:",
                f"    for _ps in range({POLISH_STEPS}):",
                "        if not _norm > 0.0:",
                "            break",
                *ind(direction("_r", "_d"), 2),
                *ind([f"_p{i} = _x{i} - _d{i}" for i in range(n)], 2),
                *ind(phi_l, 2),
                *ind(residual("_s"), 2),
                "        if not (_fin - _fin == 0.0 and _tn < _norm):",
                "            break",
                f"        {X}{one} = {Pn}{one}",
                f"        {R}{one} = {S}{one}",
                "        _norm = _tn",
                f"return ({X}{one})",
            ],
            1,
        )
        self.point_source = "\n".join(src) + "\n"
        self._point = compile_functions(self.point_source, "<flatdisc-newton-point>")["_newton_point"]

        # -- a batch: generated column functions, the iteration's loop in NumPy ---------
        phi_l, jac_l, inv_l = blocks("numpy")
        ps = [f"_p{i}" for i in range(n)]
        ws = [f"_w{i}" for i in range(n)]
        rs = [f"_r{i}" for i in range(n)]
        cy = ", ".join(carry)
        cyc = f"{cy}, " if carry else ""
        start = [f"def _start({', '.join(ps + b)}):", *ind(phi_l, 1)]
        start += ind([f"_w{i} = {row}" for i, row in enumerate(lin)], 1)
        start += ind([f"return ({', '.join(ws + [f'_f{i} - _w{i}' for i in range(n)])}, {cyc})"], 1)
        trial = [f"def _trial({', '.join(ps + ws)}):", *ind(phi_l, 1)]
        trial += ind(
            [
                *(f"_s{i} = _f{i} - _w{i}" for i in range(n)),
                f"return ({S}, {cyc}{_max_text([f'numpy.abs(_s{i})' for i in range(n)], 'numpy')})",
            ],
            1,
        )
        dirn = [f"def _direction({', '.join(ps + carry + rs)}):", *ind(jac_l + inv_l, 1)]
        dirn += ind(direction("_r", "_d"), 1)
        dirn += ind(
            [
                f"_good = (_chk - _chk == 0.0) & (_kappa <= {safe}) & _pok",
                f"return ({', '.join([f'_d{i}' for i in range(n)] + [q[ij] for ij in qn])}, _good)",
            ],
            1,
        )
        apply = [f"def _apply({', '.join([q[ij] for ij in qn] + rs)}):", *ind(direction("_r", "_d"), 1)]
        apply += ind([f"return ({', '.join(f'_d{i}' for i in range(n))},)"], 1)
        self.batch_source = "\n".join(start + trial + dirn + apply) + "\n"
        ns = compile_functions(self.batch_source, "<flatdisc-newton-batch>")
        self._start, self._trial, self._direction, self._apply = (
            ns["_start"],
            ns["_trial"],
            ns["_direction"],
            ns["_apply"],
        )
        self._tol, self._maxiter = tol, maxiter
        self._armijo, self._halvings, self._polish, self._stall = (
            ARMIJO,
            LINE_SEARCH_HALVINGS,
            POLISH_STEPS,
            STALL_FACTOR,
        )

    @staticmethod
    def _abs_keys(
        repl: list[tuple[sp.Symbol, sp.Expr]], entries: dict[int, sp.Expr], avail: set[str]
    ) -> dict[int, str]:
        """For the DΦ entries that are a symbol or its negative, possibly through a chain of
        such assignments (to symbols in ``avail``: those the DΦ part can read), the name of
        that symbol: |entry| = |symbol| exactly, so entries with the same key share one
        ``abs`` in the condition number's column sums."""
        defs = dict(repl)

        def bare(e: sp.Expr) -> sp.Symbol | None:
            if isinstance(e, sp.Symbol):
                return e
            if isinstance(e, sp.Mul) and len(e.args) == 2 and e.args[0] == -1 and isinstance(e.args[1], sp.Symbol):
                return e.args[1]
            return None

        out = {}
        for k, e in entries.items():
            sym = bare(e)
            for _ in range(len(defs)):
                nxt = None if sym is None or sym not in defs else bare(defs[sym])
                if nxt is None or str(nxt) not in avail:
                    break
                sym = nxt
            if sym is not None and str(sym) in avail:
                out[k] = str(sym)
        return out

    @staticmethod
    def _reference_jacobian(coords: Coordinates) -> np.ndarray:
        """DΦ at the operating point (else at a fixed generic point), for the pivot order."""
        n = coords.n
        points = [] if coords.operating_point is None else [np.array(coords.operating_point, dtype=float)]
        points.append(0.3 + 0.1 * np.arange(n))
        for p in points:
            J = coords.jacobian(p)
            if np.isfinite(J).all() and abs(np.linalg.det(J)) > 0.0:
                return J
        raise ValueError("no regular reference Jacobian")

    def point(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray | None:
        """ξ⁺ at one point (1-D float arrays), or None where the kernel does not decide."""
        out = _scalar_call(self._point, xi, v, self.n, self.m)
        return None if out is None else np.array(out, dtype=float)

    def batch(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ξ⁺, ok) for a batch (broadcast batch shapes); samples with ok False hold NaN
        and are for :class:`PhiInverse` to decide."""
        xi = np.asarray(xi, dtype=float)
        v = np.asarray(v, dtype=float)
        batch = np.broadcast_shapes(xi.shape[:-1], v.shape[:-1])
        n = self.n
        Xs = np.broadcast_to(xi, batch + (n,)).reshape(-1, n)
        Vs = np.broadcast_to(v, batch + (self.m,)).reshape(-1, self.m)
        N = Xs.shape[0]
        out = np.empty((N, n))
        ok = np.empty(N, dtype=bool)
        from . import newton_jit  # the compiled loop (Numba, when installed and worth compiling)

        if newton_jit.run(self, Xs, Vs, out, ok):
            return out.reshape(batch + (n,)), ok.reshape(batch)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            for s in range(0, N, self.chunk):  # chunks: the working columns stay in cache
                e = min(N, s + self.chunk)
                X = np.array(Xs[s:e].T, order="C")  # a copy: the iteration writes into its rows
                ok[s:e] = self._iterate(X, np.array(Vs[s:e].T, order="C"), e - s, out[s:e])
        return out.reshape(batch + (n,)), ok.reshape(batch)

    @staticmethod
    def _columns(values, count: int, inputs: Sequence = ()) -> list[np.ndarray]:
        """Generated outputs (arrays or constants) as fresh, writable float columns of
        length ``count`` (a constant is broadcast; an output that is one of ``inputs`` is
        copied, so that no column aliases another)."""
        out = []
        seen = {id(u) for u in inputs}
        for c in values:
            if type(c) is np.ndarray and c.shape == (count,) and c.dtype == np.float64 and id(c) not in seen:
                seen.add(id(c))
                out.append(c)
            else:
                col = np.empty(count)
                col[...] = c
                out.append(col)
        return out

    def _iterate(self, X: np.ndarray, Vc: np.ndarray, N: int, dest: np.ndarray) -> np.ndarray:
        """The batched iteration on the columns X (n, N) of one chunk (overwritten): ξ⁺ into
        the rows of ``dest`` (N, n), NaN where rejected; returns ok.

        Every operation is elementwise over the samples, so a sample's iterate does not
        depend on which others are computed with it: while most samples are active the
        generated functions run on the whole chunk and the results are kept by mask
        (``numpy.where``); once the active set is small it is gathered and iterated alone
        (:meth:`_newton`), then scattered back."""
        n = self.n
        st = _NewtonState()
        st.x = [X[i] for i in range(n)]
        o = self._start(*st.x, *Vc)
        st.w = self._columns(o[:n], N, st.x)
        st.r = self._columns(o[n : 2 * n], N, (*st.x, *st.w))
        st.c = self._columns(o[2 * n :], N, (*st.x, *st.w, *st.r))  # Φ's temporaries that DΦ reads, at x
        st.tol = self._tol * (1.0 + _abs_max(st.w))
        st.norm = _abs_max(st.r)
        st.ok = np.zeros(N, dtype=bool)
        st.failed = np.zeros(N, dtype=bool)  # rejected: for PhiInverse
        st.have = np.zeros(N, dtype=bool)  # has the DΦ⁻¹ of some iterate in Q
        st.q = None  # DΦ⁻¹ of the last iterate (where ``have``), made by the first direction
        self._newton(st, self._maxiter)
        st.ok &= ~st.failed
        self._polish_all(st)
        for i in range(n):
            dest[:, i] = st.x[i]
        dest[~st.ok] = np.nan
        return st.ok

    GATHER = 0.5
    """Fraction of a chunk below which the active samples are gathered and iterated alone."""

    def _newton(self, st: _NewtonState, iters: int) -> None:
        """At most ``iters`` Newton iterations (rules 1–4 of :mod:`.tolerances`) on ``st``."""
        n, N = self.n, st.norm.shape[0]
        for it in range(iters):
            st.ok |= (st.norm <= st.tol) & ~st.failed
            act = ~(st.ok | st.failed)
            k = int(np.count_nonzero(act))
            if k == 0:
                return
            if k < self.GATHER * N:
                idx = np.flatnonzero(act)
                sub = st.gather(idx)
                self._newton(sub, iters - it)
                st.scatter(idx, sub)
                return
            o = self._direction(*st.x, *st.c, *st.r)
            good = np.broadcast_to(o[-1], (N,))
            bad = act & ~good
            if bad.any():
                st.failed |= bad
                act &= good
                k = int(np.count_nonzero(act))
                if k == 0:
                    continue
            every = k == N
            d = o[:n]
            qs = self._columns(o[n:-1], N, (*st.x, *st.c, *st.r))
            if every or st.q is None:  # (no sample had a DΦ⁻¹: take the whole chunk's)
                st.q = qs
            else:
                st.q = [np.where(act, a, b) for a, b in zip(qs, st.q, strict=True)]
            st.have |= act
            # the line search: the full step t = 1 for every sample at once
            trial = [st.x[i] - d[i] for i in range(n)]
            o = self._trial(*trial, *st.w)
            tn = np.broadcast_to(o[-1], (N,))
            accept = act & np.isfinite(tn) & (tn < (1 - self._armijo * 1.0) * st.norm)
            na = int(np.count_nonzero(accept))
            s_new = self._columns(o[:n], N, (*trial, *st.w))
            c_new = self._columns(o[n:-1], N, (*trial, *st.w, *s_new))
            if na == N:  # the usual case: the full step for every sample
                st.x, st.r, st.c, st.norm = trial, s_new, c_new, np.array(tn)
                continue
            pend = np.flatnonzero(act & ~accept)
            Ni = st.norm[pend]
            Dp = [np.broadcast_to(d[i], (N,))[pend] for i in range(n)]
            if na:
                st.x = [np.where(accept, a, b) for a, b in zip(trial, st.x, strict=True)]
                st.r = [np.where(accept, a, b) for a, b in zip(s_new, st.r, strict=True)]
                st.c = [np.where(accept, a, b) for a, b in zip(c_new, st.c, strict=True)]
                st.norm = np.where(accept, tn, st.norm)
            if pend.size:
                self._halvings_rest(st, pend, Dp, Ni)

    def _halvings_rest(self, st: _NewtonState, pend: np.ndarray, Dp: list, Ni: np.ndarray) -> None:
        """The line search's steps t = 1/2, 1/4, … for the samples ``pend`` whose full step
        was refused (rule 3), then rule 4 for those where no step was accepted."""
        n = self.n
        Xi = np.array([st.x[i][pend] for i in range(n)])
        Wi = np.array([st.w[i][pend] for i in range(n)])
        D = np.array(Dp)
        t = np.full(pend.size, 0.5)
        pending = np.ones(pend.size, dtype=bool)
        for _ls in range(self._halvings - 1):
            p = np.flatnonzero(pending)
            if p.size == 0:
                break
            trial = Xi[:, p] - t[p] * D[:, p]
            o = self._trial(*trial, *Wi[:, p])
            tn = np.broadcast_to(o[-1], (p.size,))
            accept = np.isfinite(tn) & (tn < (1 - self._armijo * t[p]) * Ni[p])
            a = p[accept]
            if a.size:
                g = pend[a]
                s_new = self._columns(o[:n], p.size, tuple(trial))
                c_new = self._columns(o[n:-1], p.size, tuple(trial))
                for i in range(n):
                    st.x[i][g] = trial[i][accept]
                    st.r[i][g] = s_new[i][accept]
                for j in range(len(st.c)):
                    st.c[j][g] = c_new[j][accept]
                st.norm[g] = tn[accept]
            pending[a] = False
            t[p[~accept]] /= 2
        if pending.any():
            stuck = pending & ~(Ni <= st.tol[pend] * self._stall)
            st.failed[pend[stuck]] = True
            st.ok[pend[pending & ~stuck]] = True

    def _polish_all(self, st: _NewtonState) -> None:
        """Rule 5: up to POLISH_STEPS simplified Newton steps, each kept where it lowers ‖r‖∞."""
        n, N = self.n, st.norm.shape[0]
        act = st.ok & (st.norm > 0.0)
        fresh = np.flatnonzero(act & ~st.have)
        if fresh.size:  # converged at once: the DΦ⁻¹ of DΦ(ξ)
            o = self._direction(*(a[fresh] for a in st.x), *(a[fresh] for a in st.c), *(a[fresh] for a in st.r))
            good = np.broadcast_to(o[-1], (fresh.size,))
            if st.q is None:
                st.q = [np.empty(N) for _ in range(self._nq)]
            for q, col in zip(st.q, self._columns(o[n:-1], fresh.size), strict=True):
                q[fresh] = col
            st.ok[fresh[~good]] = False
            act &= st.ok
        for step in range(self._polish):
            k = int(np.count_nonzero(act))
            if k == 0:
                break
            if k >= self.GATHER * N:
                d = self._apply(*st.q, *st.r)
                trial = [st.x[i] - d[i] for i in range(n)]
                o = self._trial(*trial, *st.w)
                tn = np.broadcast_to(o[-1], (N,))
                better = act & np.isfinite(tn) & (tn < st.norm)
                s_new = self._columns(o[:n], N, trial)
                if np.count_nonzero(better) == N:
                    st.x, st.r, st.norm = trial, s_new, np.array(tn)
                else:
                    st.x = [np.where(better, a, b) for a, b in zip(trial, st.x, strict=True)]
                    if step == self._polish - 1:  # the last step: r and ‖r‖∞ are not read again
                        break
                    st.r = [np.where(better, a, b) for a, b in zip(s_new, st.r, strict=True)]
                    st.norm = np.where(better, tn, st.norm)
                act = better & (st.norm > 0.0)
                continue
            idx = np.flatnonzero(act)
            d = self._apply(*(a[idx] for a in st.q), *(a[idx] for a in st.r))
            trial = [st.x[i][idx] - d[i] for i in range(n)]
            o = self._trial(*trial, *(a[idx] for a in st.w))
            tn = np.broadcast_to(o[-1], (idx.size,))
            better = np.isfinite(tn) & (tn < st.norm[idx])
            g = idx[better]
            s_new = o[:n]
            for i in range(n):
                st.x[i][g] = trial[i][better]
                st.r[i][g] = np.broadcast_to(s_new[i], (idx.size,))[better]
            st.norm[g] = tn[better]
            act = np.zeros(N, dtype=bool)
            act[g[st.norm[g] > 0.0]] = True


def _abs_max(cols: Sequence[np.ndarray]) -> np.ndarray:
    """maxᵢ |colᵢ| elementwise (NaN where any is NaN, as ``numpy.max``)."""
    out = np.abs(cols[0])
    for c in cols[1:]:
        np.maximum(out, np.abs(c), out=out)
    return out


class _NewtonState:
    """The batched iteration's state, as lists of columns (one float array per
    coordinate) and per-sample arrays; :meth:`gather`/:meth:`scatter` move a subset."""

    x: list[np.ndarray]
    w: list[np.ndarray]
    r: list[np.ndarray]
    c: list[np.ndarray]
    q: list[np.ndarray] | None
    tol: np.ndarray
    norm: np.ndarray
    ok: np.ndarray
    failed: np.ndarray
    have: np.ndarray
    LISTS = ("x", "r", "c", "q")  # what an iteration changes (w, tol: inputs, never written)
    ARRAYS = ("norm", "ok", "failed", "have")

    def gather(self, idx: np.ndarray) -> _NewtonState:
        """The state of the samples ``idx`` (copies)."""
        sub = _NewtonState()
        for name in (*self.LISTS, "w"):
            cols = getattr(self, name)
            setattr(sub, name, None if cols is None else [a[idx] for a in cols])
        for name in (*self.ARRAYS, "tol"):
            setattr(sub, name, getattr(self, name)[idx])
        return sub

    def scatter(self, idx: np.ndarray, sub: _NewtonState) -> None:
        """Write the state of :meth:`gather`'s ``sub`` back to the samples ``idx``."""
        if self.q is None and sub.q is not None:
            self.q = [np.empty(self.norm.shape[0]) for _ in sub.q]
        for name in self.LISTS:
            if getattr(sub, name) is None:
                continue
            for a, b in zip(getattr(self, name), getattr(sub, name), strict=True):
                a[idx] = b
        for name in self.ARRAYS:
            getattr(self, name)[idx] = getattr(sub, name)
