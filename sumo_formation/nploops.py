"""NumPy's own exp and tanh inner loops and np.einsum's summation order, for the
compiled kernel (kernel.py), which calls the one and sums in the other so that it
reproduces the NumPy path to the last bit. Imports numba's LLVM layer (llvmlite)."""

from __future__ import annotations

import os

import numpy as np

# -- NumPy's own exp and tanh, called from the kernel -----------------------------------
# NumPy evaluates exp and tanh of float64 arrays with its own SIMD routines (on AVX512 or
# AVX2 machines), which differ from the C library's scalar ones in the last bit of about
# one value in four (tanh). In this event-triggered closed loop such a bit eventually
# moves a trigger by one step (0.02 m after 50 s on the paper's scenario). So the kernel
# calls NumPy's own inner loops for 'd->d' exp and tanh, found through the public
# PyUFuncObject struct (numpy/ufuncobject.h: the loop table ``functions`` and its type
# signatures ``types``), on a block of values per step exactly as NumPy's vectorised
# evaluation does. Where the struct does not look as expected the kernel falls back to
# the C library's math.exp / math.tanh (then equal to the last bit only).

def _ufunc_loop(uf) -> int | None:
    """Address of the float64 -> float64 inner loop of a NumPy ufunc, or None."""
    import ctypes

    try:
        base = id(uf)
        rd = lambda off, t: t.from_address(base + off).value  # noqa: E731
        nin, nout, nargs = rd(16, ctypes.c_int), rd(20, ctypes.c_int), rd(24, ctypes.c_int)
        functions, ntypes = rd(32, ctypes.c_void_p), rd(48, ctypes.c_int)
        name, types = rd(56, ctypes.c_void_p), rd(64, ctypes.c_void_p)
        if (nin, nout, nargs) != (1, 1, 2) or ntypes != uf.ntypes or not functions:
            return None
        if ctypes.string_at(name).decode() != uf.__name__:
            return None
        codes = ctypes.string_at(types, ntypes * nargs)
        k = uf.types.index("d->d")
        if codes[2 * k:2 * k + 2] != bytes([np.dtype("d").num] * 2):
            return None
        addr = ctypes.c_void_p.from_address(functions + ctypes.sizeof(ctypes.c_void_p) * k).value
        if not addr:
            return None
        # the loop must give what the ufunc gives
        loop = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                                ctypes.c_void_p)(addr)
        probe = np.linspace(-40.0, 3.0, 1001) ** 3 / 100.0
        out = np.empty_like(probe)
        loop((ctypes.c_void_p * 2)(probe.ctypes.data, out.ctypes.data),
             (ctypes.c_ssize_t * 1)(probe.size), (ctypes.c_ssize_t * 2)(8, 8), None)
        return addr if np.array_equal(out, uf(probe)) else None
    except Exception:  # pragma: no cover - an unexpected NumPy build
        return None


NP_LOOPS = False
if os.environ.get("SUMO_FORMATION_KERNEL_LIBM") is None:
    _exp_addr, _tanh_addr = _ufunc_loop(np.exp), _ufunc_loop(np.tanh)
    if _exp_addr and _tanh_addr:
        import llvmlite.binding as _llvm

        _llvm.add_symbol("sumo_formation_np_exp_d", _exp_addr)
        _llvm.add_symbol("sumo_formation_np_tanh_d", _tanh_addr)
        NP_LOOPS = True
if True:  # the NumPy loops' declarations
    from numba.core import types as _nt

    # void loop(char **args, npy_intp const *dimensions, npy_intp const *steps, void *data),
    # every argument passed as an address
    _loop_sig = _nt.void(_nt.intp, _nt.intp, _nt.intp, _nt.intp)
    _np_exp_loop = _nt.ExternalFunction("sumo_formation_np_exp_d", _loop_sig)
    _np_tanh_loop = _nt.ExternalFunction("sumo_formation_np_tanh_d", _loop_sig)
    if not NP_LOOPS:  # the symbols must exist for linking; these are never called
        import llvmlite.binding as _llvm
        import ctypes as _ct

        _libm_stub = _ct.CFUNCTYPE(None, _ct.c_void_p, _ct.c_void_p, _ct.c_void_p,
                                   _ct.c_void_p)(lambda *a: None)
        _llvm.add_symbol("sumo_formation_np_exp_d", _ct.cast(_libm_stub, _ct.c_void_p).value)
        _llvm.add_symbol("sumo_formation_np_tanh_d", _ct.cast(_libm_stub, _ct.c_void_p).value)


# -- np.einsum's summation order ----------------------------------------------------------
# controller.evaluate sums the RBF products with np.einsum("ijk,ijk->ij"), whose inner
# loop for a contiguous reduction (sum_of_products_contig_contig_outstride0_two at
# NumPy's x86-64 baseline) keeps two lanes: lane l takes the products l, l + 2, ...; in
# each block of eight a lane adds its four products from the last to the first, the
# rest goes in pairs (a missing second product counts as 0 * 0), and the output is
# 0 + (lane 0 + lane 1). The kernel sums in that order when it reproduces np.einsum here
# (checked at import on random data), else left to right.

def _einsum_order(a, b) -> float:
    """Reference (pure Python) of the order :func:`_einsum_dot` sums in."""
    l0 = l1 = 0.0
    n, k = len(a), 0
    while n - k >= 8:
        for o in (6, 4, 2, 0):
            l0 = a[k + o] * b[k + o] + l0
            l1 = a[k + o + 1] * b[k + o + 1] + l1
        k += 8
    while k < n:
        l0 = a[k] * b[k] + l0
        l1 = (a[k + 1] * b[k + 1] if k + 1 < n else 0.0 * 0.0) + l1
        k += 2
    return 0.0 + (l0 + l1)


def _einsum_order_matches() -> bool:
    rng = np.random.default_rng(12345)
    for m in (1, 2, 3, 7, 8, 11, 16, 19):
        a = rng.normal(size=(40, 2, m)) * np.exp(3 * rng.normal(size=(40, 2, m)))
        b = rng.random((40, 2, m))
        want = np.einsum("ijk,ijk->ij", a, b)
        for i in range(40):
            for j in range(2):
                if _einsum_order(a[i, j].tolist(), b[i, j].tolist()) != want[i, j]:
                    return False
    return True


EINSUM_PAIRS = _einsum_order_matches()
