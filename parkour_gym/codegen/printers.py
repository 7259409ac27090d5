"""Printing sympy expressions as kernel source: scalar :mod:`math` code, numpy columns, torch, JAX.

:class:`Writer` prints a *stage* (an ordered list of items) with one ``sympy.cse`` shared by
every printer, so the scalar, the batched and the compiled kernels do the same floating-point
operations in the same order (the vector environment equals the single one bit for bit).
"""

from __future__ import annotations


def torch_printer_class():
    """sympy's ``TorchPrinter``, imported without importing torch where torch is not imported
    yet: ``sympy.printing.pytorch`` imports torch (seconds) only to record its version, which
    no printed line uses, so a first use prints the same torch code without paying for it."""
    import sys

    if "sympy.printing.pytorch" not in sys.modules and "torch" not in sys.modules:
        sys.modules["torch"] = None  # sympy's import_module then finds no torch
        try:
            from sympy.printing.pytorch import TorchPrinter
        finally:
            if sys.modules.get("torch", 0) is None:
                del sys.modules["torch"]
        return TorchPrinter
    from sympy.printing.pytorch import TorchPrinter

    return TorchPrinter


class Writer:
    """Prints expressions as scalar (:mod:`math`) or batched (numpy) Python source.

    A *stage* is an ordered list of items: ``("define", name, expr)`` (computed only when a later
    item needs it), ``("check", code, condition)``, ``("finite", code, exprs)`` (the outputs,
    checked together) and ``("output", None, exprs)``. One ``sympy.cse`` over a stage's
    expressions serves both printers, and both print powers as products, so the scalar and
    the batched kernels do the same floating-point operations in the same order.
    """

    def __init__(self, sp, constants):
        from sympy.printing.numpy import NumPyPrinter
        from sympy.printing.precedence import PRECEDENCE
        from sympy.printing.pycode import PythonCodePrinter

        def print_pow(printer, expr, sqrt):
            base, exp = expr.base, expr.exp
            b = printer.parenthesize(base, PRECEDENCE["Mul"])
            if exp.is_Integer and 0 < abs(int(exp)) <= 4:
                product = "*".join([b] * abs(int(exp)))
                return f"({product})" if exp > 0 else f"(1/({product}))"
            if exp == sp.Rational(1, 2):
                return f"{sqrt}({printer.doprint(base)})"
            if exp == -sp.Rational(1, 2):
                return f"(1/{sqrt}({printer.doprint(base)}))"
            if exp.is_Rational and exp.q == 2 and 0 < exp.p <= 7:
                return "(" + "*".join([b] * (exp.p // 2) + [f"{sqrt}({printer.doprint(base)})"]) + ")"
            power = sp.Float(exp) if exp.is_Rational else exp
            return f"{b}**{printer.parenthesize(power, PRECEDENCE['Pow'])}"

        class Py(PythonCodePrinter):
            def _print_Pow(self, expr, rational=False):
                return print_pow(self, expr, "math.sqrt")

        class Np(NumPyPrinter):
            def _print_Pow(self, expr, rational=False):
                return print_pow(self, expr, "numpy.sqrt")

        TorchPrinter = torch_printer_class()

        class Torch(TorchPrinter):
            def _print_Pow(self, expr, rational=False):
                return print_pow(self, expr, "torch.sqrt")

        self.torch_printer = Torch()

        from sympy.printing.numpy import JaxPrinter

        class Jax(JaxPrinter):
            def _print_Pow(self, expr, rational=False):
                return print_pow(self, expr, "jax.numpy.sqrt")

        self.jax_printer = Jax({"fully_qualified_modules": True})

        self.sp = sp
        self.constants = constants
        self.np_printer = Np({"fully_qualified_modules": True})
        self.py_printer = Py({"fully_qualified_modules": True})

    def _stage(self, items, tag):
        """``(pending, reduced items)``: the stage's common subexpressions and its items
        rewritten in them; the constants the stage uses come first among ``pending``."""
        sp = self.sp
        exprs = []
        for kind, _, e in items:
            exprs += list(e) if kind in ("finite", "output", "root", "bracket") else [e]
        exprs = [sp.sympify(e) for e in exprs]
        free = set().union(*(e.free_symbols for e in exprs)) if exprs else set()
        constants = [(c, v) for c, v in self.constants if c in free]
        replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols(tag),
                                       optimizations="basic")
        it = iter(reduced)
        out = []
        pending = list(constants) + list(replacements)
        for kind, label, e in items:
            if kind in ("finite", "output", "root", "bracket"):
                out.append((kind, label, [next(it) for _ in e]))
            elif kind == "define":
                pending.append((label, next(it)))
            else:
                out.append((kind, label, next(it)))
        return dependency_order(pending), out

    def _emitter(self, pending, lines, printer):
        """``emit(expr)``: append the lines of the intermediates ``expr`` needs that are not
        printed yet, in dependency order (so nothing is computed before the items ahead of it,
        and an intermediate of ``T`` after the line that finds ``T``)."""
        sp = self.sp
        names = {sym for sym, _ in pending}
        done: set = set()

        def emit(expr):
            needed = set(sp.sympify(expr).free_symbols) & names
            for sym, value in reversed(pending):
                if sym in needed:
                    needed |= sp.sympify(value).free_symbols & names
            for sym, value in pending:
                if sym in needed and sym not in done:
                    lines.append(f"    {sym} = {printer.doprint(value)}")
                    done.add(sym)

        return emit

    # -- scalar --------------------------------------------------------------------------

    def scalar_stage(self, items, tag, lines, result: str, as_float: bool = False) -> None:
        """Append the lines of a stage that returns ``(code, ...)`` at the first failed check.

        Each intermediate is computed just before the first item that needs it, so nothing is
        evaluated (no division, no square root) before the conditions listed ahead of it hold.
        ``result`` is the tuple returned on failure after the code; ``as_float`` makes each
        output a float (an integer constant too: numba's tuples then have one type).
        """
        pr = self.py_printer
        pending, items = self._stage(items, tag)
        emit = self._emitter(pending, lines, pr)

        for kind, label, e in items:
            if kind == "check":
                emit(e)
                lines.append(f"    if not {pr.doprint(e)}:")
                lines.append(f"        return {label}, {result}")
            elif kind == "root":
                # the guard's coefficients in t (highest first) and t_max: T, the first
                # crossing (parkour_gym.codegen.roots); NaN: none within t_max
                for item in e:
                    emit(item)
                *coefficients, t_max = (pr.doprint(item) for item in e)
                lines.append(f"    T = {_crossing_call(coefficients, t_max)}")
                lines.append("    if not T == T:")
                lines.append(f"        return {label}, {result}")
            elif kind == "bracket":
                # t_max and the flight's arguments: T, the certified first crossing of a smooth
                # guard (parkour_gym.codegen.smooth_roots); NaN: none within t_max
                for item in e:
                    emit(item)
                t_max, *args = (pr.doprint(item) for item in e)
                lines.append(f"    T = _first_crossing_smooth(({', '.join(args)},), float({t_max}))")
                lines.append("    if not T == T:")
                lines.append(f"        return {label}, {result}")
            else:
                for item in e:
                    emit(item)
                printed = [pr.doprint(item) for item in e]
                if as_float:
                    printed = [f"float({p})" for p in printed]
                lines.append(f"    _out = ({', '.join(printed)},)")
                if kind == "finite":
                    # Finite outputs whose sum overflows are finite: check those one by one.
                    total = " + ".join(f"_out[{i}]" for i in range(len(e)))
                    each = " and ".join(f"math.isfinite(_out[{i}])" for i in range(len(e)))
                    lines.append(f"    if not math.isfinite({total}):")
                    lines.append(f"        if not ({each}):")
                    lines.append(f"            return {label}, {result}")

    def batch_stage(self, items, tag, lines, checks: list, backend: str = "numpy") -> list[str]:
        """Append a stage's lines computing every row; each check's mask is appended to
        ``checks`` as ``(code, name)``. Returns the printed outputs of the stage.

        ``backend`` ``"numpy"``: on ``(B,)`` columns (``_zero`` and ``B`` defined ahead);
        ``"jax"``: on one row of JAX scalars (``jax.numpy``, vectorized by ``jax.vmap``; the
        guard's crossing by :func:`parkour_gym.jax.roots.first_crossing`).
        """
        pr = self.jax_printer if backend == "jax" else self.np_printer
        lib = "jax.numpy" if backend == "jax" else "numpy"
        pending, items = self._stage(items, tag)
        emit = self._emitter(pending, lines, pr)
        outputs = []
        for kind, label, e in items:
            for item in (e if isinstance(e, list) else [e]):
                emit(item)
            if kind == "check":
                name = f"_c{len(checks)}"
                lines.append(f"    {name} = {pr.doprint(e)}")
                checks.append((label, name))
            elif kind == "root":
                *coefficients, t_max = (pr.doprint(item) for item in e)
                if backend == "jax":
                    lines.append(f"    T = _first_crossing(({', '.join(coefficients)},), {t_max})")
                else:
                    lines.append("    _coefficients = numpy.array((" + ", ".join(
                        f"({c}) + _zero" for c in coefficients) + ",)).T")
                    lines.append(f"    _t_max = ({t_max}) + _zero")
                    rows = [f"_coefficients[_r, {i}]" for i in range(len(coefficients))]
                    lines.append(f"    T = numpy.array([{_crossing_call(rows, '_t_max[_r]')} "
                                 "for _r in range(B)])")
                name = f"_c{len(checks)}"
                lines.append(f"    {name} = ~{lib}.isnan(T)")
                checks.append((label, name))
            elif kind == "bracket":
                t_max, *args = (pr.doprint(item) for item in e)
                if backend == "jax":
                    lines += [f"    _a = ({', '.join(args)},)",
                              "    T = _first_crossing_smooth(lambda _t: _jax_guard_value(_t, _a), "
                              "lambda _t: _jax_guard_rate(_t, _a), lambda _l, _h: "
                              f"_jax_guard_rate_bounds(_l, _h, _a), {t_max})"]
                else:  # each row on Python floats, as the scalar kernel
                    lines.append("    _rows = numpy.array((" + ", ".join(
                        f"({a}) + _zero" for a in args) + ",)).T.tolist()")
                    lines.append(f"    _t_max = (({t_max}) + _zero).tolist()")
                    lines.append("    T = numpy.array([_first_crossing_smooth(tuple(_rows[_r]), "
                                 "_t_max[_r]) for _r in range(B)])")
                name = f"_c{len(checks)}"
                lines.append(f"    {name} = ~{lib}.isnan(T)")
                checks.append((label, name))
            else:
                outputs = [f"{tag}_out{i}" for i in range(len(e))]
                lines += [f"    {name} = ({pr.doprint(item)}) + _zero"
                          for name, item in zip(outputs, e, strict=True)]
                if kind == "finite":
                    name = f"_c{len(checks)}"
                    lines.append(f"    {name} = " + " & ".join(f"{lib}.isfinite({o})" for o in outputs))
                    checks.append((label, name))
        return outputs

    def start_state(self, eqs, x, params, code_of, compiled: bool = False) -> str:
        """``start_state(x_1..x_n, p_1..) -> (code, 0.0, None)``: the flight conditions that
        depend on the state and the parameters alone (no input, no flight time), in check order.

        A state that fails one of them fails the next impact whatever the inputs (the
        ParkourBot's ``q1dot = 0``); the environments refuse it as a start. Constants count as
        the state's when their own expressions are.
        """
        sp = self.sp
        allowed = set(x) | set(params)
        allowed |= {c for c, value in eqs.constants.items()
                    if sp.sympify(value).free_symbols <= allowed}
        items = [("check", code_of[r], c) for r, c, _ in eqs.flight_conditions
                 if sp.sympify(c).free_symbols <= allowed]
        lines = [f"@_scalar({len(x) + len(params)})"] if compiled else []
        lines.append(f"def start_state({', '.join(str(v) for v in x + params)}):")
        result = "0.0" if compiled else "0.0, None"
        self.scalar_stage(items, "_z", lines, result)
        lines.append(f"    return 0, {result}")
        return "\n".join(lines)

    def flight_head(self, name, args, finite, code, result, compiled: bool = False) -> list[str]:
        """The first lines of a scalar stage function: ``code`` when an argument of ``finite``
        is not finite (a sum is finite only if every term is; only then can it overflow with
        finite terms, so the terms are checked one by one where it is not)."""
        return ([f"@_scalar({len(args)})"] if compiled else []) + [
            f"def {name}({', '.join(args)}):",
            f"    if not math.isfinite({' + '.join(finite)}):",
            f"        if not ({' and '.join(f'math.isfinite({v})' for v in finite)}):",
            f"            return {code}, {result}"]

    def smooth_guard_functions(self, guard_t, t, args, prefix="", decorator="",
                               jax=False) -> str:
        """The three functions of a smooth guard's certified search
        (:mod:`parkour_gym.codegen.smooth_roots`), ``{prefix}_guard_value(t, _a)``,
        ``{prefix}_guard_rate(t, _a)`` and ``{prefix}_guard_rate_bounds(_t_lo, _t_hi, _a) ->
        (lo, hi)`` (an interval enclosure of ``g'`` on ``[_t_lo, _t_hi]``,
        :func:`parkour_gym.codegen.intervals.interval_lines`), ``_a`` the flight's ``args``
        (symbols) as a tuple; ``jax``: on JAX scalars."""
        from parkour_gym.codegen.intervals import interval_lines

        sp = self.sp
        unpack = f"    {', '.join(str(a) for a in args)}, = _a"
        head = [decorator] if decorator else []
        rate = sp.diff(guard_t, t)
        out = []
        for name, expr in (("value", guard_t), ("rate", rate)):
            lines = [*head, f"def {prefix}_guard_{name}(t, _a):"]
            if jax:
                lines += ["    import jax.numpy", "", unpack, "    _zero = 0.0 * t"]
                outputs = self.batch_stage([("output", None, [expr])], "_g", lines, [], backend="jax")
                lines.append(f"    return {outputs[0]}")
            else:
                lines.append(unpack)
                self.scalar_stage([("output", None, [expr])], "_g", lines, "", as_float=True)
                lines.append("    return _out[0]")
            out.append("\n".join(lines))
        printer = self.jax_printer if jax else self.py_printer
        body, lo, hi = interval_lines(rate, t, "_t_lo", "_t_hi",
                                      printer, jax=jax)
        lines = [*head, f"def {prefix}_guard_rate_bounds(_t_lo, _t_hi, _a):"]
        if jax:
            lines += ["    import jax.numpy", "",
                      "    from parkour_gym.jax.intervals import (_iabs, _icos, _icosh, _imul, "
                      "_ipow, _ipowr, _iscale, _isin)", ""]
        lines += [unpack, *body, f"    return {lo}, {hi}"]
        out.append("\n".join(lines))
        return "\n\n\n".join(out) + "\n"

    # -- batched derivatives -------------------------------------------------------------

    def _columns(self, x, u, params, with_T, time_arg):
        return [line for line, _ in self._column_lines(x, u, params, with_T, time_arg)]

    def _column_lines(self, x, u, params, with_T, time_arg):
        """``(line, symbol)`` reading each argument's column or value."""
        sp = self.sp
        lines = [(f"    {s} = X[:, {i}]", s) for i, s in enumerate(x)]
        lines += [(f"    {s} = U[:, {i}]", s) for i, s in enumerate(u)]
        lines += [(f"    {s} = P[{i}]", s) for i, s in enumerate(params)]
        if with_T:
            lines.append(("    T = T_", sp.Symbol("T", real=True)))
        if time_arg:
            lines.append(("    t = t_", sp.Symbol("t", real=True)))
        return lines

    def batch_function(self, name, x, u, params, with_T, outputs, time_arg=False,
                       symmetric=False) -> str:
        """A function filling ``(B, *shape)`` arrays entry by entry (constant entries come from
        a cached template; only the columns and parameters used are read)."""
        pr = self.np_printer
        args, flat, fixed, pending, items, used = self._entries(u, with_T, time_arg, outputs,
                                                                 symmetric)
        lines = [f"def {name}({', '.join(args)}):", "    B = len(X)"]
        lines += [line for line, sym in self._column_lines(x, u, params, with_T, time_arg) if sym in used]
        lines += [f"    {sym} = {pr.doprint(value)}" for sym, value in pending]
        head = []
        for label, shape, _ in outputs:  # the arrays are named _<label>: no symbol starts with _
            layout = f"_{name}_{label}"
            head.append(f"{layout} = len(_LAYOUTS)\n_LAYOUTS.append(({shape!r}, {tuple(fixed[label])!r}))")
            lines.append(f"    _{label} = _filled(B, {layout})")
        for (label, index, _), e in zip(flat, items[0][2] if items else [], strict=True):
            at = ", ".join(str(i) for i in index)
            target = f"_{label}[:, {at}]" if index else f"_{label}[:]"
            lines.append(f"    {target} = {pr.doprint(e)}")
            if symmetric and len(index) == 3 and index[2] != index[1]:
                lines.append(f"    _{label}[:, {index[0]}, {index[2]}, {index[1]}] = _{label}[:, {at}]")
        lines.append(f"    return {', '.join('_' + label for label, _, _ in outputs)}")
        return "\n".join(head) + "\n\n\n" + "\n".join(lines)


    def _entries(self, u, with_T, time_arg, outputs, symmetric):
        """What a batched function computes: ``(args, flat, fixed, pending, items, used)``: its
        arguments, the non-constant entries ``(label, index, expr)``, the constant entries per
        output, the common subexpressions, the entries rewritten in them, the symbols read."""
        sp = self.sp
        args = (["X"] + (["U"] if u else []) + (["T_"] if with_T else [])
                + (["t_"] if time_arg else []) + ["P"])
        flat, fixed = [], {label: [] for label, _, _ in outputs}
        for label, _, entries in outputs:
            for index, e in entries.items():
                if symmetric and len(index) == 3 and index[2] < index[1]:
                    continue
                e = sp.sympify(e)
                if e.is_number:
                    if e != 0:
                        fixed[label].append((*index, float(e)))
                        if symmetric and len(index) == 3 and index[2] != index[1]:
                            fixed[label].append((index[0], index[2], index[1], float(e)))
                else:
                    flat.append((label, index, e))
        pending, items = self._stage([("output", None, [e for _, _, e in flat])], "_b")
        used = set().union(*(v.free_symbols for _, v in pending), *(e.free_symbols for _, _, e in flat))
        return args, flat, fixed, pending, items, used

    def loop_function(self, name, x, u, params, with_T, outputs, time_arg=False,
                      symmetric=False) -> str:
        """:meth:`batch_function`'s function compiled: the same entries in scalar :mod:`math`
        code, in a loop over the rows (``@njit``)."""
        pr = self.py_printer
        args, flat, fixed, pending, items, used = self._entries(u, with_T, time_arg, outputs,
                                                                 symmetric)
        lines = ["@_jit", f"def {name}({', '.join(args)}):", "    B = X.shape[0]"]
        column = {sym: line for line, sym in self._column_lines(x, u, params, with_T, time_arg)}
        for sym, line in column.items():  # the parameters once, outside the loop
            if sym in used and "P[" in line:
                lines.append(line)
        for label, shape, _ in outputs:
            lines.append(f"    _{label} = numpy.zeros((B, {', '.join(str(d) for d in shape)}))"
                         if shape else f"    _{label} = numpy.zeros(B)")
        lines.append("    for _r in range(B):")
        for sym, line in column.items():
            if sym in used and "P[" not in line:
                lines.append("    " + line.replace("[:, ", "[_r, ").replace("= T_", "= T_[_r]")
                             .replace("= t_", "= t_[_r]"))
        lines += [f"        {sym} = {pr.doprint(value)}" for sym, value in pending]
        for label, _, _ in outputs:
            for *index, value in fixed[label]:
                lines.append(f"        _{label}[{', '.join(str(i) for i in ['_r', *index])}] = {value!r}")
        for (label, index, _), e in zip(flat, items[0][2] if items else [], strict=True):
            at = ", ".join(str(i) for i in ["_r", *index])
            lines.append(f"        _{label}[{at}] = {pr.doprint(e)}")
            if symmetric and len(index) == 3 and index[2] != index[1]:
                lines.append(f"        _{label}[_r, {index[0]}, {index[2]}, {index[1]}] = _{label}[{at}]")
        if not flat and not any(fixed.values()):
            lines.append("        pass")
        lines.append(f"    return {', '.join('_' + label for label, _, _ in outputs)}")
        return "\n".join(lines)


def _crossing_call(coefficients: list[str], t_max: str) -> str:
    """The call finding a guard's first crossing (:mod:`parkour_gym.codegen.roots`): on scalars
    for a polynomial of degree <= 2 (no array), on an array of coefficients above."""
    floats = [f"float({c})" for c in coefficients]
    if len(floats) <= 3:
        floats = ["0.0"] * (3 - len(floats)) + floats
        return f"_first_crossing_quadratic({', '.join(floats)}, {t_max})"
    return f"_first_crossing(numpy.array(({', '.join(floats)},)), {t_max})"


def dependency_order(pending):
    """``(symbol, expression)`` pairs ordered so that each follows those it uses (stable)."""
    names = {sym for sym, _ in pending}
    ordered, placed = [], set()
    rest = list(pending)
    while rest:
        keep = []
        for sym, value in rest:
            if (value.free_symbols & names) - placed - {sym}:
                keep.append((sym, value))
            else:
                ordered.append((sym, value))
                placed.add(sym)
        if len(keep) == len(rest):
            raise ValueError(f"circular definitions among {[str(s) for s, _ in keep]}")
        rest = keep
    return ordered
