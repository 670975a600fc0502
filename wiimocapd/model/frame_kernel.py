"""One frame through a network bank in one compiled call: the live path of the neural models.

Batches go through numpy's BLAS (`_NetBank.__call__`), which is what BLAS is for. One frame is
a chain of matrix-vector products where it is not: numpy pays ~1 µs per call (~25 per frame)
and each call reads its whole weight matrix, 2.7 MB per frame for the default in float32, more
than a core's L2, so the step is bound by streaming weights from L3. This kernel (numba,
compiled on first use) is one call that walks a small program of the bank's layers, reads
16-bit weights (half the bytes) and skips the weight rows of inputs that are zero: after a ReLU
about half of every hidden layer is, so a frame reads 0.7-0.8 MB. The GIL is released while it
runs, so the controller reader threads are not held up.

`_NetBank` builds the program (int64 rows, one per operation) and the flat arrays it points
into: ``q`` (int16 weights, row-major), ``scale`` (float32, one per weight row: a weight is
``q * scale`` of its row), ``bias`` (float32), ``index`` (int64). The kernel knows nothing of
networks, only of three operations on the activations ``act`` (float32) and the output ``out``
(float64, which starts at the summed output bias):

- ``GATHER  i n base dst``: ``act[dst + k] = act[base + index[i + k]]`` for k < n
- ``DENSE   U a H w s b x xs y ys``: for each unit u < U, with W_u the (a, H) block at
  ``q[w + u*a*H]`` and its row scales at ``scale[s + u*a]``:
  ``act[y + u*ys : +H] = relu(bias[b + u*H : +H] + act[x + u*xs : +a] @ W_u)``
- ``OUTPUT  a C w s x i``: ``out[index[i + c]] += (act[x : x+a] @ W)[c]`` for c < C, W the
  (a, C) block at ``q[w]``, its row scales at ``scale[s]``
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

GATHER, DENSE, OUTPUT = 0, 1, 2
#: width of a program row: the opcode and up to 10 operands
ROW = 11


def _compiled(fn: Any) -> Any:
    """``fn`` compiled, its machine code cached on disk (beside this file, in the user's cache
    or in ``NUMBA_CACHE_DIR``, which the systemd unit sets) so that a process does not spend a
    few seconds compiling it again; in memory only where no cache directory is writable."""
    try:
        return numba.njit(fn, cache=True, nogil=True, fastmath=True, boundscheck=False)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(fn, cache=False, nogil=True, fastmath=True, boundscheck=False)


@_compiled
def _nonzero(x: Any, into: Any) -> int:  # pragma: no cover
    """Write the indices of the nonzero entries of ``x`` to ``into``; return their count.
    Branch-free (every index is written, the count advances by ``x[i] != 0``): ReLU zeros
    fall at random, and a branch per entry mispredicted half the time cost ~10 µs a frame."""
    n = 0
    for i in range(len(x)):
        into[n] = i
        n += x[i] != 0.0
    return n


@_compiled
def _accumulate(acc: Any, x: Any, W: Any, scale: Any, nzi: Any) -> None:  # pragma: no cover
    """``acc += x @ (W * scale[:, None])`` for the (len(x), len(acc)) int16 block ``W``
    (row-major, flat), reading only the rows of nonzero ``x``."""
    H = acc.shape[0]
    nz = _nonzero(x, nzi)
    for k in range(nz):
        i = nzi[k]
        xi = x[i] * scale[i]
        wr = W[i * H:(i + 1) * H]
        for j in range(H):
            acc[j] += xi * np.float32(wr[j])


@_compiled
def run(prog: Any, q: Any, scale: Any, bias: Any, index: Any, act: Any,
        out: Any) -> None:  # pragma: no cover
    """Execute ``prog`` (see the module docstring); compiled, so not seen by coverage."""
    nzi = np.empty(act.shape[0], dtype=np.int64)  # any layer has fewer inputs than act
    # every index below is a loop counter into a slice: numba then needs no negative-index
    # wraparound and LLVM vectorises the inner loops
    for r in range(prog.shape[0]):
        op = prog[r, 0]
        if op == GATHER:
            src, n, base, dst = prog[r, 1], prog[r, 2], prog[r, 3], prog[r, 4]
            idx, into, frm = index[src:src + n], act[dst:dst + n], act[base:]
            for i in range(n):
                into[i] = frm[idx[i]]
        elif op == DENSE:
            U, a, H, w, s, b = prog[r, 1], prog[r, 2], prog[r, 3], prog[r, 4], prog[r, 5], prog[r, 6]
            x, xs, y, ys = prog[r, 7], prog[r, 8], prog[r, 9], prog[r, 10]
            acc = np.empty(H, dtype=np.float32)
            for u in range(U):
                xin = act[x + u * xs:x + u * xs + a]
                Wu = q[w + u * a * H:w + (u + 1) * a * H]
                su = scale[s + u * a:s + (u + 1) * a]
                acc[:] = bias[b + u * H:b + (u + 1) * H]
                _accumulate(acc, xin, Wu, su, nzi)
                yo = act[y + u * ys:y + u * ys + H]
                for j in range(H):
                    yo[j] = acc[j] if acc[j] > 0.0 else 0.0
        else:  # OUTPUT
            a, C, w, s, x, cols = prog[r, 1], prog[r, 2], prog[r, 3], prog[r, 4], prog[r, 5], prog[r, 6]
            acc = np.zeros(C, dtype=np.float32)
            xin, Wm, su, idx = act[x:x + a], q[w:w + a * C], scale[s:s + a], index[cols:cols + C]
            _accumulate(acc, xin, Wm, su, nzi)
            for c in range(C):
                out[idx[c]] += acc[c]
