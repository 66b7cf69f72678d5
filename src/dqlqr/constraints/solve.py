r"""The QP of the constrained step, and the solver that solves it.

.. math::

    \min_{\dot q}\ \tfrac12 \lVert N \dot q - b \rVert^2 + \tfrac12 \lambda \lVert \dot q \rVert^2
    \quad \text{s.t.} \quad l \le \dot q \le u, \quad A \dot q \le c,

i.e. ``1/2 qdot' H qdot + f' qdot`` with ``H = N'N + lambda I``, ``f = -N'b`` (``b = -u``, the
law's command). The joint limits are the box ``[l, u]`` (:mod:`dqlqr.constraints.rows`), the
obstacle rows ``A qdot <= c``.

**lambda.** :data:`REGULARISATION` ``= 1e-6`` (in the units of ``N'N``). It makes ``H``
positive definite on a redundant arm (``N'N`` has rank 6 for 7 joints), where it picks the
smallest-norm ``qdot`` among those equally good for the task, as the pseudo-inverse does. It is
the square of a damped-least-squares damping (``(N'N + mu^2 I)^-1 N'b`` for ``mu^2 = lambda``):
``mu = 1e-3``, a tenth of the pseudo-inverse's full damping at a singularity (``damping =
0.01``, :class:`dqlqr.control.Pseudoinverse`). Away from singularities (``s_min >= 0.01``,
where the pseudo-inverse is undamped) the QP's unconstrained minimiser is within
``lambda / s_min^2 <= 1e-2`` relative of ``N^+ b``, and typically ``1e-6``; the loop never uses
it there, since a ``qdot`` that satisfies every row is used as the pseudo-inverse gave it.

**The posture term.** With a ``[posture]`` (:class:`dqlqr.posture.NullspacePosture`), whose
null-space velocity ``p`` the unconstrained ``qdot`` carries, the regularisation pulls towards
it instead of towards zero, ``1/2 lambda ||qdot - p||^2`` (``f = -N'b - lambda p``): on a
redundant arm the QP then takes the posture's motion in the task's null space, as the
unconstrained step does (the null-space part of its unconstrained minimiser is ``p`` exactly,
``N'N`` being zero there), and a solved step does not drop it. Without a posture ``p = 0``.

**Solvers.** ``"daqp"`` (the default: a dual active-set solver for small dense problems; its
own ``daqp.solve`` is called, the box as its simple bounds), ``"quadprog"`` and ``"proxqp"``
(also called through their own APIs), or any other backend :mod:`qpsolvers` has installed, by
name (through ``qpsolvers.solve_qp``, about 10 us more a call). Measured on these problems
(``benchmarks/bench_constraints.py``): see the how-to page ``docs/howto/constraints.md``.

**Infeasible rows.** When no ``qdot`` satisfies every row (an obstacle row against a
velocity limit, say), :meth:`QPSolver.solve_relaxed` solves the problem again with one slack
``s_j >= 0`` per obstacle row, ``A qdot - s <= c``, at the cost
``SLACK_LINEAR sum(s) + 1/2 SLACK_QUADRATIC ||s||^2``: the box (position, velocity) still
holds, the obstacle rows give way as little as the penalty allows.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.errors import InputError, MissingExtra

Array = NDArray[np.float64]

#: lambda of the module docstring.
REGULARISATION = 1e-6
#: The slack's penalty (linear, per m/s of relaxation, and quadratic): large against the task
#: term (of order ``||b||^2 <= 1``), so that a relaxed row gives way only as far as it must.
SLACK_LINEAR = 1e3
SLACK_QUADRATIC = 1e6
#: The default backend.
DEFAULT_SOLVER = "daqp"
#: Backends called through their own API (the others go through qpsolvers).
DIRECT = ("daqp", "quadprog", "proxqp")
#: What stands for an infinite bound in the solvers' arrays (daqp reads >= 1e30 as none).
_INF = 1e30


class _Constant(dict[int, Array]):
    """Constant arrays by size, made once: ``_NO_ROWS[n]`` (0, n), ``_MINUS[r]`` (r,) of -1e30."""

    def __init__(self, make: Callable[[int], Array]) -> None:
        super().__init__()
        self.make = make

    def __missing__(self, n: int) -> Array:
        a = self[n] = self.make(n)
        return a


_NO_ROWS = _Constant(lambda n: np.zeros((0, n)))
_MINUS = _Constant(lambda r: np.full(r, -_INF))
_EMPTY = np.zeros(0)


def _finite_or_inf(bound: Any) -> Array:
    """A bound as an array, ``-+1e30`` and beyond as infinite (no bound)."""
    b = np.array(bound, dtype=np.float64)
    b[np.abs(b) >= _INF] = np.copysign(np.inf, b[np.abs(b) >= _INF])
    return b


def installed_solvers() -> list[str]:
    """The QP backends that can be named: the direct ones importable here, and every
    backend :mod:`qpsolvers` finds (if it is installed)."""
    import importlib.util

    names = [
        n
        for n, module in (("daqp", "daqp"), ("quadprog", "quadprog"), ("proxqp", "proxsuite"))
        if importlib.util.find_spec(module) is not None
    ]
    if importlib.util.find_spec("qpsolvers") is not None:
        import qpsolvers

        names += [n for n in qpsolvers.available_solvers if n not in names]
    return names


class QPProblem:
    """The arrays of one QP, ``n`` variables and ``r`` rows, made once and written in place:
    ``H (n, n)``, ``f (n,)``, ``A (r, n)`` and the bounds stacked as daqp takes them,
    ``upper = [u; c]`` and ``lower = [l; -1e30...]`` (``n + r``, the box first); ``box_lower``,
    ``box_upper`` (``l``, ``u``) and ``c`` are views of them. All are C-contiguous (daqp reads
    its arrays so without checking), which writing into them (``problem.H[:] = ...``, ``out=``)
    keeps: they are never to be rebound. A problem belongs to one run: a solver's workspace
    kept in it (``workspace``) starts each solve from the last one's active set, so a run's
    numbers depend on its own steps only.
    """

    def __init__(self, n: int, r: int) -> None:
        self.H, self.f = np.zeros((n, n)), np.zeros(n)
        self.A = np.zeros((r, n))
        self.upper = np.full(n + r, _INF)
        self.lower = np.full(n + r, -_INF)
        self.box_lower, self.box_upper = self.lower[:n], self.upper[:n]
        self.c = self.upper[n:]
        # solved again and again (a run's steps): a solver may keep a workspace here (daqp's
        # Model, set up once and updated, about a third cheaper a call than daqp.solve)
        self.reuse = True
        self.workspace: Any = None

    @classmethod
    def of(
        cls, H: Array, f: Array, lower: ArrayLike, upper: ArrayLike, A: Array, c: Array
    ) -> QPProblem:
        """The problem of these arrays (as :meth:`QPSolver.solve` takes them), in arrays of its
        own where they are not C-contiguous: a strided view (a block of a larger matrix) gave
        daqp a wrong ``x`` with a success flag."""
        problem = cls.__new__(cls)
        problem.H, problem.f, problem.A = (np.ascontiguousarray(v) for v in (H, f, A))
        problem.upper = np.concatenate((upper, c))
        problem.lower = np.concatenate((lower, _MINUS[c.shape[0]]))
        n = problem.H.shape[0]
        problem.box_lower, problem.box_upper = problem.lower[:n], problem.upper[:n]
        problem.c = problem.upper[n:]
        problem.reuse, problem.workspace = False, None  # solved once
        return problem


class QPSolver:
    """One backend, called as :meth:`solve` ``(H, f, lower, upper, A, c) -> qdot or None``.

    ``None`` means the backend found no solution (infeasible, or it failed): the caller then
    relaxes (:meth:`solve_relaxed`).
    """

    def __init__(self, name: str = DEFAULT_SOLVER) -> None:
        self.name = name
        self._solve: Callable[..., Array | None]
        # daqp's exit flag >= 1 means a finite solution; the others are checked
        self._finite = name == "daqp"
        # daqp takes the stacked bounds of :class:`QPProblem`; the others box and rows apart
        self._split = name != "daqp"
        if name == "daqp":
            self._solve = self._daqp()
        elif name == "quadprog":
            self._solve = self._quadprog()
        elif name == "proxqp":
            self._solve = self._proxqp()
        else:
            self._solve = self._qpsolvers(name)

    def solve(
        self,
        H: Array,
        f: Array,
        lower: ArrayLike,
        upper: ArrayLike,
        A: Array | None,
        c: Array | None,
    ) -> Array | None:
        """``argmin 1/2 x'Hx + f'x`` s.t. ``lower <= x <= upper``, ``A x <= c``; None if none.

        ``lower``, ``upper``: arrays or lists of floats, infinite or ``-+1e30`` where none.
        """
        if A is None or c is None:
            A, c = _NO_ROWS[H.shape[0]], _EMPTY
        return self.solve_problem(QPProblem.of(H, f, lower, upper, A, c))

    def solve_problem(self, problem: QPProblem) -> Array | None:
        """:meth:`solve` of the problem held in ``problem``'s arrays (:class:`QPProblem`: what
        the constraint stage writes in place each solved step, nothing allocated)."""
        H, f, A, upper, lower = problem.H, problem.f, problem.A, problem.upper, problem.lower
        if self._split:
            n = H.shape[0]
            x = self._solve(H, f, lower[:n], upper[:n], A, upper[n:])
        else:
            x = self._solve(problem)
        if x is None or (not self._finite and not np.all(np.isfinite(x))):
            return None
        return x

    def solve_relaxed(
        self, H: Array, f: Array, lower: Array, upper: Array, A: Array, c: Array
    ) -> tuple[Array, Array] | None:
        """The problem with the rows ``A x <= c`` relaxed by slacks (module docstring):
        ``(x, s)``, or None if even that fails (the box itself is empty)."""
        n, r = H.shape[0], A.shape[0]
        Hs = np.zeros((n + r, n + r))
        Hs[:n, :n] = H
        Hs[n:, n:] = SLACK_QUADRATIC * np.eye(r)
        fs = np.concatenate((f, np.full(r, SLACK_LINEAR)))
        As = np.hstack((A, -np.eye(r)))
        lo = np.concatenate((lower, np.zeros(r)))
        hi = np.concatenate((upper, np.full(r, _INF)))
        x = self.solve(Hs, fs, lo, hi, As, c)
        if x is None:
            return None
        return x[:n], np.maximum(x[n:], 0.0)

    # ------------------------------------------------------------------ backends

    @staticmethod
    def _daqp() -> Callable[..., Array | None]:
        try:
            from daqp import Model, solve
        except ImportError:  # pragma: no cover - daqp is a dependency
            raise MissingExtra("the QP solver daqp is not installed: pip install daqp") from None

        senses: dict[int, NDArray[np.int32]] = {}

        def run(problem: QPProblem) -> Array | None:
            # the box as daqp's simple bounds (the first entries), the rows after them; the
            # arrays C-contiguous (QPProblem's own, or made so by QPProblem.of)
            H, f, A, upper, lower = problem.H, problem.f, problem.A, problem.upper, problem.lower
            n = upper.shape[0]
            sense = senses.get(n)
            if sense is None:
                sense = senses[n] = np.zeros(n, dtype=np.int32)
            if not problem.reuse:
                x, _, exitflag, _ = solve(H, f, A, upper, lower, sense)
                return x if exitflag >= 1 else None
            model = problem.workspace
            if model is None:  # the problem's own daqp workspace, set up once
                model = problem.workspace = Model()
                model.setup(H, f, A, upper, lower, sense)
            else:  # daqp's update takes no empty A: None keeps it
                model.update(H, f, A if A.shape[0] else None, upper, lower)
            x, _, exitflag, _ = model.solve()
            return x if exitflag >= 1 else None

        return run

    @staticmethod
    def _quadprog() -> Callable[..., Array | None]:
        try:
            from quadprog import solve_qp
        except ImportError:
            raise MissingExtra(
                'the QP solver quadprog is not installed: pip install "dqlqr[qp]"'
            ) from None

        def run(H: Array, f: Array, lo: Any, hi: Any, A: Array, c: Array) -> Array | None:
            # quadprog: min 1/2 x'Gx - a'x  s.t.  C'x >= b
            lo, hi = _finite_or_inf(lo), _finite_or_inf(hi)
            eye = np.eye(lo.shape[0])
            up, down = np.isfinite(hi), np.isfinite(lo)
            C = np.vstack((-eye[up], eye[down], -A)).T
            b = np.concatenate((-hi[up], lo[down], -c))
            try:
                return np.asarray(solve_qp(H, -f, C, b, 0)[0])
            except ValueError:  # "constraints are inconsistent, no solution"
                return None

        return run

    @staticmethod
    def _proxqp() -> Callable[..., Array | None]:
        try:
            from proxsuite import proxqp
        except ImportError:
            raise MissingExtra(
                'the QP solver proxqp is not installed: pip install "dqlqr[qp]"'
            ) from None
        solved = proxqp.QPSolverOutput.PROXQP_SOLVED

        def run(H: Array, f: Array, lo: Any, hi: Any, A: Array, c: Array) -> Array | None:
            lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
            r = c.shape[0]
            res = proxqp.dense.solve(
                H,
                f,
                None,
                None,
                A if r else None,
                np.full(r, -_INF) if r else None,
                c if r else None,
                l_box=np.clip(lo, -_INF, _INF),
                u_box=np.clip(hi, -_INF, _INF),
                eps_abs=1e-10,
            )
            return np.array(res.x) if res.info.status == solved else None

        return run

    @staticmethod
    def _qpsolvers(name: str) -> Callable[..., Array | None]:
        try:
            import qpsolvers
        except ImportError:
            raise MissingExtra(
                f'the QP solver {name!r} needs qpsolvers: pip install "dqlqr[qp]" (or name '
                f"one of {', '.join(DIRECT)})"
            ) from None
        if name not in qpsolvers.available_solvers:
            raise InputError.about(
                "solver",
                f"expected an installed QP solver, one of "
                f"{', '.join(installed_solvers())}, got {name!r}",
            )

        def run(H: Array, f: Array, lo: Any, hi: Any, A: Array, c: Array) -> Array | None:
            lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
            kwargs: dict[str, Any] = {
                "lb": np.clip(lo, -_INF, _INF),
                "ub": np.clip(hi, -_INF, _INF),
            }
            if c.shape[0]:
                kwargs.update(G=A, h=c)
            x = qpsolvers.solve_qp(H, f, solver=name, **kwargs)
            return None if x is None else np.asarray(x)

        return run
