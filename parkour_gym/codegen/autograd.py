"""The torch and JAX backends: one flight and impact without the checks, for autograd.

``step_torch(x..., u..., p...) -> (T, [x_plus...])`` on torch tensors and ``step_jax`` on JAX
arrays (closed-form impact times), the autograd peers of ``parkour-bench-plan``; printed from
the same derivation and common subexpressions as the numpy and numba kernels.
"""

from __future__ import annotations


def autograd_source(d, gen) -> str:
    """``step_torch`` and ``step_jax`` of a closed-form :class:`Derivation` (``""`` for a
    guard-only one: its impact time is a root search, not an expression)."""
    if d.guard_only:
        return ""
    args = [str(v) for v in d.x + d.u + d.params]
    items = [("define", d.T, d.duration), ("output", None, list(d.delta.subs(
        dict(zip(d.x, d.x_minus, strict=True)), simultaneous=True)))]
    pending, reduced = gen._stage(items, "_t")
    out = []
    for library, pr in (("torch", gen.torch_printer), ("jax", gen.jax_printer)):
        lines = [f"def step_{library}({', '.join(args)}):",
                 f"    import {'jax.numpy' if library == 'jax' else library}", ""]
        lines += [f"    {sym} = {pr.doprint(value)}" for sym, value in pending]
        lines.append(f"    return T, [{', '.join(pr.doprint(e) for e in reduced[0][2])}]")
        out.append("\n".join(lines))
    return "\n\n".join(out) + "\n"
