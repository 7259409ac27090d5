"""One derivation of a system to the sources of its generated kernel modules (sympy needed).

The numpy module (numpy kernels, the torch and JAX autograd steps and the checked JAX step) and
the compiled (numba) module come from the same :func:`~parkour_gym.codegen.derivation.derive`;
:mod:`~parkour_gym.codegen.cache` stamps, keys and loads them.
"""

from __future__ import annotations


def generate_sources(spec, controls: tuple[str, ...]) -> tuple[str, str]:
    """The sources of the numpy kernel module and of the compiled (numba) one, from one
    derivation (sympy needed); a definition error is one ``ValueError`` line."""
    import sympy as sp

    from parkour_gym.codegen.autograd import autograd_source
    from parkour_gym.codegen.derivation import built_equations, derive
    from parkour_gym.codegen.jax_kernels import jax_source
    from parkour_gym.codegen.numba_kernels import numba_source
    from parkour_gym.codegen.numpy_kernels import numpy_source
    from parkour_gym.codegen.printers import Writer

    built = built_equations(spec)  # once a process, shared with the cache key
    if built[1].flow is not None:
        from parkour_gym.codegen.integrated import integrated_sources

        return integrated_sources(spec, tuple(controls), built)
    d = derive(spec, tuple(controls), built)
    gen = Writer(sp, d.constants)
    numpy_module = (numpy_source(d, gen) + "\n\n" + autograd_source(d, gen) + "\n\n"
                    + jax_source(d, gen))
    return numpy_module, numba_source(d, gen)


def generate_source(spec, controls: tuple[str, ...]) -> str:
    """The Python source of the numpy kernel module of ``spec`` with ``controls`` (sympy needed)."""
    return generate_sources(spec, controls)[0]
