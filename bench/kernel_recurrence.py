"""The kernel with the Gaussian nodes evaluated by their recurrence, for
bench/kernel_cost.py ``--recurrence`` only.

The package's kernel (``sumo_formation.kernel``) takes one exp per node and vehicle-axis
entry (11 on the paper's scenario, NumPy's SIMD loop over a block's values). The nodes'
centres are equally spaced (spacing h), so with ``d = (v - c_q) / zeta`` at the node q
nearest to v and ``delta = h / zeta`` their values also follow

    K_{q+1} = K_q R,  R <- R exp(-2 delta^2),  from R = exp(2 delta d - delta^2) upwards,

and the same downwards from ``exp(-2 delta d - delta^2)``: 3 exps per entry (the node's
``-d^2`` and the two ratios') and a product per node. Starting at the nearest node no
value that matters underflows. The values differ from the NumPy path's in the last bits,
so this is a build to time, not one the package runs.

:func:`kernel_for` builds it from the kernel's own source (``kernel._build``) with the
RBF basis' three places replaced (the constants, the scratch arrays, phase 1), so that
the two builds differ in the basis only and the comparison stays one of the basis when
the rest of the kernel changes. Each replaced text must occur once in the kernel's
source: where it no longer does, :func:`patched_source` raises (update the texts below
to the kernel's). Compiled without numba's cache (the patched source has no file).
"""

from __future__ import annotations

import inspect
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sumo_formation import _jit, kernel  # noqa: E402

numba = _jit.numba()
from numba.extending import register_jitable  # noqa: E402


def rbf_node(v, c0, h, m):
    """The node nearest to v: ``floor((v - c0) / h + 0.5)`` within [0, m - 1], 0 for NaN
    or a single node."""
    if m < 2 or not h > 0.0:
        return 0
    u = (v - c0) / h + 0.5
    if not u >= 1.0:  # also NaN
        return 0
    if u >= m - 1:
        return m - 1
    return int(math.floor(u))


def rbf_arguments(v, centre, width, two_delta, delta_sq):
    """The three exponents at the nearest node: the node's ``-d^2`` and the ratios'
    ``2 delta d - delta^2`` (up) and ``-2 delta d - delta^2`` (down), ``d = (v - c) /
    zeta``."""
    d = (v - centre) / width
    return -d * d, two_delta * d - delta_sq, -(two_delta * d) - delta_sq


#: (text in kernel._build, its replacement)
PATCHES = (
    # the recurrence's constants, from the centres (equally spaced) and the width
    ("""        width = law_k[controller.K_WIDTH]
""", """        width = law_k[controller.K_WIDTH]
        rbf_c0 = centres[0]
        rbf_h = (centres[m - 1] - centres[0]) / (m - 1) if m > 1 else 0.0
        rbf_delta = rbf_h / width
        rbf_two_delta = 2.0 * rbf_delta
        rbf_delta_sq = rbf_delta * rbf_delta
        rbf_ratio = math.exp(-2.0 * rbf_delta_sq)
"""),
    # 3 exps per entry into their own array (the basis then filled by the products)
    ("""            n_ex = m * E
            ex_in = np.empty(n_ex)
            ex_val = ex_out.reshape(n_ex)
""", """            n_ex = 3 * E
            ex_in = np.empty(n_ex)
            ex_val = np.empty(n_ex)
            near = np.empty(E, dtype=np.int64)
"""),
    # phase 1: the nearest node's and the two ratios' exponents; after the exps, the
    # products upwards and downwards
    ("""                for q in range(m):
                    cq = centres[q]
                    for e in range(E):
                        ex_in[q * E + e] = controller.rbf_argument(v[g0 + e], cq, width)
""", """                for e in range(E):
                    ve = v[g0 + e]
                    qn = rbf_node(ve, rbf_c0, rbf_h, m)
                    near[e] = qn
                    a0, a1, a2 = rbf_arguments(ve, centres[qn], width, rbf_two_delta,
                                               rbf_delta_sq)
                    ex_in[e] = a0
                    ex_in[E + e] = a1
                    ex_in[2 * E + e] = a2
"""),
    ("""                # -- phase 2: controller.evaluate""", """                for e in range(E):
                    qn = near[e]
                    k_q = ex_val[e]
                    ex_out[qn, e] = k_q
                    kk = k_q
                    rr = ex_val[E + e]
                    for q in range(qn + 1, m):
                        kk = kk * rr
                        ex_out[q, e] = kk
                        rr = rr * rbf_ratio
                    kk = k_q
                    rr = ex_val[2 * E + e]
                    for q in range(qn - 1, -1, -1):
                        kk = kk * rr
                        ex_out[q, e] = kk
                        rr = rr * rbf_ratio
                # -- phase 2: controller.evaluate"""),
)


def patched_source() -> str:
    """``kernel._build``'s source with :data:`PATCHES` applied."""
    src = inspect.getsource(kernel._build)
    for old, new in PATCHES:
        if src.count(old) != 1:
            raise RuntimeError("bench/kernel_recurrence.py: kernel._build no longer holds, "
                               f"once, the text it replaces:\n{old}")
        src = src.replace(old, new)
    return src


_KERNELS: dict = {}


def kernel_for(rule: str, parallel: bool = False):
    """The recurrence's build of ``kernel.kernel_for(rule, parallel)`` (same arguments)."""
    key = (rule, bool(parallel))
    fn = _KERNELS.get(key)
    if fn is None:
        space = {**vars(kernel), "rbf_node": register_jitable(rbf_node),
                 "rbf_arguments": register_jitable(rbf_arguments)}
        exec(compile(patched_source(), "<bench/kernel_recurrence.py>", "exec"), space)
        fire = kernel.triggers.module(rule).fire
        py = space["_build"](kernel.prange if parallel else range, fire,
                             _jit.fingerprint(*kernel._entries(rule)))
        options = {**kernel._OPTIONS, "cache": False}
        fn = _KERNELS[key] = numba.njit(parallel=bool(parallel), **options)(py)
    return fn
