"""A peer of the project's planners: CasADi + IPOPT on the multiple-shooting formulation.

The same task (system, start, stage costs, control box) written as a controls engineer would
hand it to an NLP solver: every impact's control ``xi_k`` ``(m,)`` and every post-impact state
``x_k^+`` ``(n,)`` are decision variables (and the impact time ``tau_k`` when some time weight
``w_k`` is nonzero), the impact step as equality constraints::

    x_k^+ = F(x_{k-1}^+, xi_k) = Delta(flight(x_{k-1}^+, T_k), u_k),   T_k = T(x_{k-1}^+, u_k)
    tau_k = tau_{k-1} + T_k                                           (only with some w_k > 0)

with ``x_0^+ = task.x0``, ``tau_0 = task.tau0`` and ``u_k`` the impact's full inputs (the
controls and the system's scheduled values, :meth:`~parkour_gym.symbolic.SymbolicSystem.
impact_inputs`), the control box of :func:`planners.bounds.control_bounds` as variable bounds,
the states and times free, and the cost of :meth:`parkour_gym.tasks.Task.stage_cost`::

    J = sum_k 1/2 (x_k^+ - x_{k,d})^T Q_k (x_k^+ - x_{k,d}) + 1/2 w_k (tau_k - tau_{k,d})^2

The model is the system's own definition: its sympy ``Equations`` (``flight``, the closed-form
``duration``, ``impact_map`` and the ``constants`` such as the ParkourBot's ``wall = sign
q1dot``, evaluated at the take-off state in the flight and at the pre-impact state in the
impact map, as the project's kernels do; CasADi's ``sign`` has derivative 0, the project's
"evaluated, not differentiated") translated term by term into CasADi SX expressions
(:func:`impact_step`), with the parameters' values substituted. Only systems whose impact time
has a closed form can be written this way: a guard-only or integrated flight raises a one-line
``ValueError``. The system's feasibility conditions (``flight_conditions`` and
``impact_conditions``: the ParkourBot's leg pointing at the wall ahead, ``T > 0``, ``T <=
max_flight_time``, above the floor, a compressed leg, enough radial energy, a rebound away from
the wall) are inequality constraints ``c_k >= 0`` (strict ones as ``>= 0``; the ones that are
not inequalities, ``q1dot != 0``, left out): the project's rollout rejects a trajectory that
fails one, and without them IPOPT, whose states move apart from the controls, ends on the
6-impact climb where the formulas hold but the body rebounds into the wall. The returned
controls are checked by the project's own rollout (:meth:`~parkour_gym.tasks.Task.cost`).

Layout (impact-major, so the KKT matrix is banded): the decision vector ``w = [xi_1, x_1^+,
(tau_1), xi_2, x_2^+, (tau_2), ...]``, ``N (m + n (+1))`` entries, in the controls' and the
state's units (the ParkourBot: radians; lengths and lengths per time); the constraints ``g``
per impact ``[x_k^+ - F(x_{k-1}^+, xi_k) (n), (tau_k - tau_{k-1} - T_k), c_k (C)]``, the
first ``n (+1)`` equal to 0, the conditions in ``[0, inf)``.

IPOPT's options (:data:`IPOPT_OPTIONS`, the rest IPOPT's defaults: exact Hessian of the
Lagrangian from CasADi's algorithmic differentiation, ``hessian_approximation = exact``; the
sparse KKT system solved by MUMPS, ``linear_solver = mumps``; monotone barrier update):
``tol = 1e-12`` (:data:`DEFAULT_TOL`, the scaled NLP error at which it stops: on the 6-impact
climb the cost is then within 4e-10 relative of Gauss-Newton's at ``tol = 1e-9``, at IPOPT's
``1e-10`` within 3e-8, at ``1e-8`` 1e-6; the rest of the NLP error is the barrier of the bounds
and conditions), ``print_level = 0``, ``sb = yes`` (no banner) and CasADi's ``print_time =
False``: nothing is printed. The acceptable-level heuristic is IPOPT's default (``acceptable_tol
= 1e-6`` over 15 iterations), reported as ``status = "Solved_To_Acceptable_Level"``.

The initial guess is the task's (``task.initial_guess``) or the given controls, the states
and times their rollout (:meth:`~parkour_gym.tasks.Task.rollout`), as a user would start it.

Needs casadi (``pip install -e .[bench]``), imported on first use: this module imports without.
"""

from __future__ import annotations

import math
import time

import numpy as np

from parkour_gym.errors import ImpactError
from parkour_gym.tasks import Task
from planners.bounds import control_bounds

#: IPOPT's stopping tolerance (its scaled NLP error) by default.
DEFAULT_TOL = 1e-12

#: The options given to ``casadi.nlpsol(..., "ipopt", ...)`` besides ``ipopt.tol``.
IPOPT_OPTIONS = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"}


# -- sympy -> CasADi ------------------------------------------------------------------------


def _functions():
    """sympy function class -> CasADi function, for the translation."""
    import casadi as ca
    import sympy as sp

    return {sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.asin: ca.asin, sp.acos: ca.acos,
            sp.atan: ca.atan, sp.atan2: ca.atan2, sp.sinh: ca.sinh, sp.cosh: ca.cosh,
            sp.tanh: ca.tanh, sp.exp: ca.exp, sp.log: ca.log, sp.Abs: ca.fabs, sp.sign: ca.sign,
            sp.floor: ca.floor, sp.ceiling: ca.ceil}


def to_casadi(expr, env: dict, memo: dict | None = None):
    """The sympy expression ``expr`` as a CasADi SX expression.

    Args:
        expr: a sympy expression of the symbols in ``env``.
        env: sympy symbol -> its value (a CasADi SX expression or a number).
        memo: shared sub-expressions already translated (a dict kept between calls on the same
            ``env``, so that common sub-trees are built once).

    Raises:
        ValueError: for a symbol not in ``env`` or a construct with no CasADi counterpart
            (a ``Piecewise``, a relational).
    """
    import casadi as ca
    import sympy as sp

    memo = {} if memo is None else memo
    functions = _functions()

    def walk(e):
        if e in memo:
            return memo[e]
        if e in env:
            out = env[e]
        elif e.is_Number or isinstance(e, sp.NumberSymbol):
            out = float(e)
        elif e.is_Symbol:
            raise ValueError(f"symbol {e} has no value (known: {', '.join(map(str, env))})")
        elif e.is_Add:
            out = walk(e.args[0])
            for a in e.args[1:]:
                out = out + walk(a)
        elif e.is_Mul:
            out = walk(e.args[0])
            for a in e.args[1:]:
                out = out * walk(a)
        elif e.is_Pow:
            base, exp = walk(e.args[0]), e.args[1]
            if exp == sp.Rational(1, 2):
                out = ca.sqrt(base)
            elif exp == -sp.Rational(1, 2):
                out = 1.0 / ca.sqrt(base)
            elif exp == -1:
                out = 1.0 / base
            elif exp.is_Integer and exp > 0:
                out = ca.constpow(base, int(exp))
            else:
                out = base ** walk(exp)
        elif type(e) in (sp.Max, sp.Min):
            pair = ca.fmax if type(e) is sp.Max else ca.fmin
            out = walk(e.args[0])
            for a in e.args[1:]:
                out = pair(out, walk(a))
        elif e.func in functions:
            out = functions[e.func](*(walk(a) for a in e.args))
        else:
            raise ValueError(f"no CasADi counterpart of {type(e).__name__} ({e})")
        memo[e] = out
        return out

    return walk(sp.sympify(expr))


def closed_form_equations(system):
    """The system's checked sympy ``Equations`` and ``Symbols``, for a closed-form impact time.

    Raises:
        ValueError: one line naming why the multiple-shooting constraints cannot be written:
            no symbolic definition, an integrated flight, or a guard-only impact time.
    """
    from parkour_gym.codegen.derivation import equations_of
    from parkour_gym.definition import Symbols

    spec = getattr(system, "spec", None)
    name = getattr(spec, "name", type(system).__name__)
    if spec is None or not hasattr(system, "impact_inputs_batch"):
        raise ValueError(f"casadi_peer: {name} has no symbolic definition (a SystemSpec's "
                         "Equations), so its impact step cannot be written as CasADi expressions")
    symbols = Symbols(spec)
    eqs = equations_of(spec, symbols)
    if eqs.flow is not None:
        raise ValueError(f"casadi_peer: system {name!r} has an integrated flight (Equations.flow), "
                         "no closed-form flight map or impact time for the multiple-shooting "
                         "constraints x_k^+ = F(x_{k-1}^+, xi_k)")
    if eqs.duration is None:
        raise ValueError(f"casadi_peer: system {name!r} is guard-only (Equations.guard without "
                         "duration): its impact time is a root of the guard, not a closed form, "
                         "so x_k^+ = F(x_{k-1}^+, xi_k) has no closed form")
    return eqs, symbols


def _relational_rows(condition) -> list:
    """The expressions that must be ``>= 0`` for the sympy ``condition`` to hold (an inequality;
    an ``Eq`` gives two; strict and non-strict alike); ``[]`` for anything else (``Ne``,
    ``And``, ...)."""
    import sympy as sp

    if isinstance(condition, sp.Eq):
        return [condition.lhs - condition.rhs, condition.rhs - condition.lhs]
    if isinstance(condition, sp.StrictGreaterThan | sp.GreaterThan):
        return [condition.lhs - condition.rhs]
    if isinstance(condition, sp.StrictLessThan | sp.LessThan):
        return [condition.rhs - condition.lhs]
    return []


def step_function(system):
    """One flight and impact of a closed-form system as a CasADi function, with its conditions.

    Returns:
        ``(function, reasons)``: ``casadi.Function("impact_step", [x (n,), u (M,)], [x_plus
        (n,), T, c (C,)])`` of the take-off state ``x`` and the impact's full inputs ``u`` (the
        spec's input order): the post-impact state, the flight's duration and the system's
        feasibility conditions as ``c >= 0`` (each inequality of ``flight_conditions`` in the
        take-off state, the inputs and ``T``, then of ``impact_conditions`` in the pre-impact
        state and the inputs, as ``lhs - rhs`` or ``rhs - lhs``; conditions that are not
        inequalities, such as ``q1dot != 0``, are left out); ``reasons`` names each row of
        ``c``. The system's parameter values are constants in it.

    Raises:
        ValueError: for a system without a closed-form impact time (:func:`closed_form_equations`).
    """
    import casadi as ca

    eqs, s = closed_form_equations(system)
    n, M = len(s.state), len(s.inputs)
    x, u = ca.SX.sym("x", n), ca.SX.sym("u", M)
    params = {p: float(getattr(system.params, p.name)) for p in s.params}
    inputs = {sym: u[i] for i, sym in enumerate(s.inputs)}

    def with_constants(state_env):
        env = {**state_env, **inputs, **params}
        memo: dict = {}
        for c, value in eqs.constants.items():  # constants are in the state, inputs, parameters
            env[c] = to_casadi(value, env, memo)
        return env, memo

    takeoff, memo = with_constants({sym: x[i] for i, sym in enumerate(s.state)})
    T = to_casadi(eqs.duration, takeoff, memo)
    takeoff[s.t] = takeoff[s.T] = T
    x_minus = [to_casadi(e, takeoff, memo) for e in eqs.flight]
    rows, reasons = [], []
    for reason, condition, _ in eqs.flight_conditions:
        for expr in _relational_rows(condition):
            rows.append(to_casadi(expr, takeoff, memo))
            reasons.append(reason)
    pre, memo = with_constants(dict(zip(s.state, x_minus, strict=True)))
    x_plus = ca.vertcat(*(to_casadi(e, pre, memo) for e in eqs.impact_map))
    for reason, condition, _ in eqs.impact_conditions:
        for expr in _relational_rows(condition):
            rows.append(to_casadi(expr, pre, memo))
            reasons.append(reason)
    c = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    function = ca.Function("impact_step", [x, u], [x_plus, T, c], ["x", "u"], ["x_plus", "T", "c"])
    return function, tuple(reasons)


def impact_step(system):
    """``casadi.Function("impact_step", [x, u], [x_plus, T, c])`` of :func:`step_function`."""
    return step_function(system)[0]


# -- the NLP ----------------------------------------------------------------------------------


class MultipleShooting:
    """The multiple-shooting NLP of a task, built once and solved by IPOPT (module docstring).

    Args:
        task: the task; its system must have a closed-form impact time.
        tol: IPOPT's ``tol``.
        options: more ``nlpsol`` options (``{"ipopt.max_iter": 100}``), over :data:`IPOPT_OPTIONS`.
        conditions: impose the system's feasibility conditions (:func:`step_function`'s ``c >=
            0``) as inequality constraints; without them IPOPT may end where the model's
            formulas hold but the physics does not (the 6-impact climb: a rebound into the wall).

    Attributes:
        timed: whether the impact times are decision variables (some ``w_k > 0``).
        width: variables per impact, ``m + n (+ 1)``.
        lbx, ubx: the variables' bounds, shape ``(N width,)``.
        lbg, ubg: the constraints' bounds, shape ``(N rows,)``: 0 for the equalities, ``[0, inf)``
            for the conditions.
        reasons: per impact, the name of each constraint row: ``"step"`` (``x_k^+``), ``"time"``
            (``tau_k``), then the condition's reason.
        constraints: ``casadi.Function`` ``w -> g``, the rows impact-major.
        build_seconds: wall time of building the NLP and IPOPT's solver.

    Raises:
        ValueError: for a system without a closed-form impact time.
    """

    def __init__(self, task: Task, tol: float = DEFAULT_TOL, options: dict | None = None,
                 conditions: bool = True):
        import casadi as ca

        start = time.perf_counter()
        system = task.system
        step, reasons = step_function(system)
        N, n, m = task.n_impacts, system.state_dim, system.control_dim
        self.task, self.N, self.n, self.m = task, N, n, m
        self.timed = bool(np.any(task.time_weights))
        self.width = m + n + int(self.timed)
        w = ca.SX.sym("w", self.width * N)
        W = ca.reshape(w, self.width, N)  # column k: impact k+1's [xi, x^+, (tau)]
        XI, X = W[:m, :], W[m:m + n, :]
        # The full inputs: the scheduled values, with the controls' rows replaced.
        fixed = system.impact_inputs_batch(np.arange(1, N + 1), np.zeros((N, m))).T
        index = [system.input_names.index(c) for c in system.controls]
        U = ca.vertcat(*(XI[index.index(i), :] if i in index else ca.DM(fixed[i]).T
                         for i in range(fixed.shape[0])))
        X_prev = ca.horzcat(ca.DM(task.x0), X[:, :-1])
        X_next, T, C = step.map(N)(X_prev, U)
        g, self.reasons = [X - X_next], ["step"] * n
        E = X - ca.DM(task.targets.T)
        quad = 0
        Q = task.weights
        for i, j in zip(*np.nonzero(np.any(Q != 0.0, axis=0)), strict=True):
            quad = quad + ca.dot(ca.DM(Q[:, i, j]), (E[i, :] * E[j, :]).T)
        f = 0.5 * quad
        if self.timed:
            TAU = W[m + n, :]
            tau_prev = ca.horzcat(ca.DM(float(task.tau0)), TAU[:, :-1])
            g.append(TAU - tau_prev - T)
            self.reasons.append("time")
            dt = TAU - ca.DM(task.time_targets).T
            f = f + 0.5 * ca.dot(ca.DM(task.time_weights), (dt * dt).T)
        n_equal = len(self.reasons)
        if conditions and reasons:
            g.append(C)
            self.reasons += list(reasons)
        G = ca.vec(ca.vertcat(*g))  # impact-major, as w
        rows = len(self.reasons)
        self.equality = np.tile(np.arange(rows) < n_equal, N)
        self.lbg = np.zeros(N * rows)
        self.ubg = np.where(self.equality, 0.0, np.inf)
        self.constraints = ca.Function("constraints", [w], [G])
        lo, hi = control_bounds(task)
        lbx = np.full((N, self.width), -np.inf)
        ubx = np.full((N, self.width), np.inf)
        lbx[:, :m], ubx[:, :m] = lo.reshape(N, m), hi.reshape(N, m)
        self.lbx, self.ubx = lbx.ravel(), ubx.ravel()
        self.solver = ca.nlpsol("solver", "ipopt", {"x": w, "f": f, "g": G},
                                {**IPOPT_OPTIONS, "ipopt.tol": float(tol), **(options or {})})
        self.build_seconds = time.perf_counter() - start

    def pack(self, controls) -> np.ndarray:
        """``w`` of the controls ``(N, m)`` and their rollout's states (and times), ``(N width,)``.

        Raises:
            ImpactError: if the controls are infeasible.
        """
        traj = self.task.rollout(controls)
        cols = [traj.controls, traj.x_plus] + ([traj.taus[:, None]] if self.timed else [])
        return np.concatenate(cols, axis=1).ravel()

    def unpack(self, w) -> np.ndarray:
        """The controls ``(N, m)`` in ``w``."""
        return np.asarray(w, dtype=float).reshape(self.N, self.width)[:, :self.m].copy()

    def residuals(self, w) -> np.ndarray:
        """The equality constraints at ``w``, shape ``(N, n (+1))`` (zero on the model)."""
        g = np.asarray(self.constraints(w), dtype=float).ravel()
        return g[self.equality].reshape(self.N, -1)

    def condition_values(self, w) -> np.ndarray:
        """The feasibility conditions' rows at ``w``, shape ``(N, C)`` (``>= 0`` where feasible;
        ``C = 0`` without ``conditions``)."""
        g = np.asarray(self.constraints(w), dtype=float).ravel()
        return g[~self.equality].reshape(self.N, -1)

    def solve(self, initial_guess=None) -> dict:
        """Solve from ``initial_guess`` (controls ``(N, m)``; default the task's), states rolled out.

        Returns:
            ``x`` (controls ``(N, m)``), ``cost`` (``task.cost(x)``, the project's rollout;
            NaN if infeasible, then ``error`` says why), ``ipopt_cost`` (IPOPT's objective),
            ``iterations``, ``seconds`` (the solver call only), ``build_seconds``,
            ``success``, ``status`` (IPOPT's return status), ``constraint_violation`` (the
            largest ``|x_k^+ - F(...)|`` (and ``|tau_k - ...|``) at the solution).
        """
        guess = self.task.initial_guess if initial_guess is None else initial_guess
        w0 = self.pack(guess)
        start = time.perf_counter()
        sol = self.solver(x0=w0, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        seconds = time.perf_counter() - start
        stats = self.solver.stats()
        w = np.asarray(sol["x"], dtype=float).ravel()
        controls = self.unpack(w)
        out = {"x": controls, "ipopt_cost": float(sol["f"]), "iterations": int(stats["iter_count"]),
               "seconds": seconds, "build_seconds": self.build_seconds,
               "success": bool(stats["success"]), "status": str(stats["return_status"]),
               "constraint_violation": float(np.abs(self.residuals(w)).max(initial=0.0))}
        try:
            out["cost"] = float(self.task.cost(controls))
        except ImpactError as exc:
            out["cost"], out["error"] = math.nan, str(exc)
        return out


def solve_ipopt(task: Task, initial_guess=None, tol: float = DEFAULT_TOL,
                options: dict | None = None) -> dict:
    """Build the task's multiple-shooting NLP and solve it with IPOPT once.

    Args:
        task: the task (a system with a closed-form impact time).
        initial_guess: starting controls ``(N, m)`` or ``(N,)``; default ``task.initial_guess``.
        tol: IPOPT's ``tol``.
        options: more ``nlpsol`` options.

    Returns:
        :meth:`MultipleShooting.solve`'s dict (``x``, ``cost``, ``ipopt_cost``,
        ``iterations``, ``seconds``, ``build_seconds``, ``success``, ``status``, ...).

    Raises:
        ValueError: for a system without a closed-form impact time (one line).
        ImportError: without casadi (``pip install -e .[bench]``).
    """
    return MultipleShooting(task, tol, options).solve(initial_guess)
