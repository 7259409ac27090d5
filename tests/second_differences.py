"""Second central differences of a map, for the second-derivative tests (test_hessian.py,
test_flow_hessian.py), and the filter that keeps Hypothesis to feasible points."""

from __future__ import annotations

import numpy as np
from hypothesis import assume

from parkour_gym.errors import ImpactError

EPS2 = 1e-4  # step of the second differences of values


def second_differences(fun, w, eps=EPS2):
    """``d^2 fun / d w_a d w_c`` by the four-point central formula, shape ``out + (p, p)``."""
    p = len(w)
    out = np.empty(np.shape(fun(w)) + (p, p))
    eye = np.eye(p) * eps
    for a in range(p):
        for c in range(p):
            out[..., a, c] = (fun(w + eye[a] + eye[c]) - fun(w + eye[a] - eye[c])
                              - fun(w - eye[a] + eye[c]) + fun(w - eye[a] - eye[c])) / (4 * eps**2)
    return out


def feasible(fun, *args):
    """``fun(*args)``, a Hypothesis example discarded where an impact of it cannot happen."""
    try:
        return fun(*args)
    except ImpactError:
        assume(False)
