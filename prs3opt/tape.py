"""An evaluator of CasADi SX Functions of its own: the instruction tape run by NumPy.

A CasADi ``SXFunction`` is a list of scalar instructions (``OP_INPUT``, ``OP_MUL``,
``OP_SIN``, ..., ``OP_OUTPUT``) over a small work vector. :class:`Tape` reads that list once
and runs it with NumPy over many samples at a time, so that the dense check
(:mod:`prs3opt.verify`) evaluates the symbolic model through code that shares nothing with
the compiled libraries the solver uses (:mod:`prs3opt.model.cache`) nor with CasADi's
virtual machine, and is faster than either's Python-facing map for long plans (one NumPy
operation per instruction over a block of samples).

:meth:`Tape.enclose` runs the same tape in interval arithmetic: given a box of inputs (a
lower and an upper value per input entry, for many boxes at once) it returns an enclosure of
every output over the box. The rules are the classical ones (Moore, *Interval Analysis*,
1966): exact ranges for each elementary operation, sums and products of ranges for the
rest, an unbounded range where an operation's domain is left or a pole is crossed. The
enclosure holds up to floating-point rounding (no outward rounding); its overestimate
shrinks with the width of the box. The check between the grid's samples
(:mod:`prs3opt.between_samples`) uses it to bound a time-varying patient wrench.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

__all__ = ["Tape", "TapeError", "SAMPLES_PER_BLOCK"]

#: Samples evaluated at once (the work vector holds sz_w arrays of this length).
SAMPLES_PER_BLOCK = 8192

_PI = np.pi
_HALF_PI = 0.5 * np.pi


class TapeError(ValueError):
    """A Function the tape cannot run (not an SXFunction, or an operation it does not know)."""


#: The NumPy ufunc of each operation (values): ``f(inputs..., out=...)``.
_UNARY: dict[int, Callable[..., np.ndarray]] = {
    ca.OP_NEG: np.negative, ca.OP_SQ: np.square, ca.OP_SQRT: np.sqrt, ca.OP_SIN: np.sin,
    ca.OP_COS: np.cos, ca.OP_TAN: np.tan, ca.OP_ASIN: np.arcsin, ca.OP_ACOS: np.arccos,
    ca.OP_ATAN: np.arctan, ca.OP_EXP: np.exp, ca.OP_LOG: np.log, ca.OP_FABS: np.abs,
    ca.OP_TANH: np.tanh,
    ca.OP_TWICE: lambda a, out: np.multiply(a, 2.0, out=out),
    ca.OP_INV: lambda a, out: np.divide(1.0, a, out=out),
    ca.OP_SIGN: np.sign,
    ca.OP_NOT: lambda a, out: np.copyto(out, a == 0.0),
}
_BINARY: dict[int, Callable[..., np.ndarray]] = {
    ca.OP_ADD: np.add, ca.OP_SUB: np.subtract, ca.OP_MUL: np.multiply, ca.OP_DIV: np.divide,
    ca.OP_FMIN: np.fmin, ca.OP_FMAX: np.fmax, ca.OP_ATAN2: np.arctan2, ca.OP_POW: np.power,
    ca.OP_CONSTPOW: np.power,
    # the comparisons and logic of if_else (1.0 or 0.0, as the virtual machine gives them)
    ca.OP_LT: lambda a, b, out: np.copyto(out, a < b),
    ca.OP_LE: lambda a, b, out: np.copyto(out, a <= b),
    ca.OP_EQ: lambda a, b, out: np.copyto(out, a == b),
    ca.OP_NE: lambda a, b, out: np.copyto(out, a != b),
    ca.OP_AND: lambda a, b, out: np.copyto(out, (a != 0.0) & (b != 0.0)),
    ca.OP_OR: lambda a, b, out: np.copyto(out, (a != 0.0) | (b != 0.0)),
    ca.OP_IF_ELSE_ZERO: lambda a, b, out: np.copyto(out, np.where(a != 0.0, b, 0.0)),
}
#: The operations whose value is 0 or 1.
_LOGICAL = (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_AND, ca.OP_OR, ca.OP_NOT)


def _pow(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return np.power(a, b)


class Tape:
    """An SX Function's instructions, run by NumPy over samples (values) or boxes (ranges).

    Parameters
    ----------
    fun : casadi.Function
        An SX Function (``fun.is_a("SXFunction")``); an MX Function is expanded first.

    Raises
    ------
    TapeError
        For an operation outside the model's and the expression language's set.

    Examples
    --------
    >>> import casadi as ca, numpy as np
    >>> t = ca.SX.sym("t")
    >>> tape = Tape(ca.Function("f", [t], [ca.sin(t) * t]))
    >>> float(tape(np.array([[2.0]]))[0][0, 0]) == np.sin(2.0) * 2.0
    True
    >>> lo, hi = tape.enclose([np.array([[0.0]])], [np.array([[np.pi / 2]])])
    >>> float(lo[0][0, 0]), round(float(hi[0][0, 0]), 12)
    (0.0, 1.570796326795)
    """

    def __init__(self, fun: ca.Function) -> None:
        if not fun.is_a("SXFunction"):
            fun = fun.expand()
        self.name = fun.name()
        self.size_in = [fun.nnz_in(i) for i in range(fun.n_in())]
        self.size_out = [fun.nnz_out(i) for i in range(fun.n_out())]
        self.n_work = int(fun.sz_w())
        code = []
        for k in range(fun.n_instructions()):
            op = fun.instruction_id(k)
            ins, outs = fun.instruction_input(k), fun.instruction_output(k)
            if op == ca.OP_CONST:
                code.append((op, outs[0], (float(fun.instruction_constant(k)),)))
            elif op == ca.OP_INPUT:
                code.append((op, outs[0], tuple(ins)))
            elif op == ca.OP_OUTPUT:
                code.append((op, ins[0], tuple(outs)))
            elif op in _UNARY:
                code.append((op, outs[0], (ins[0],)))
            elif op in _BINARY:
                code.append((op, outs[0], (ins[0], ins[1])))
            else:
                raise TapeError(f"{self.name}: operation {op} is not supported by the tape")
        self.code = tuple(code)

    def _inputs(self, args: tuple[np.ndarray, ...]) -> tuple[list[np.ndarray], int]:
        if len(args) != len(self.size_in):
            raise ValueError(f"{self.name}: {len(args)} inputs given, {len(self.size_in)}"
                             " expected")
        arrays = []
        for a, size in zip(args, self.size_in, strict=True):
            arr = np.asarray(a, dtype=float)
            arr = arr.reshape(1, size) if arr.ndim < 2 else arr.reshape(arr.shape[0], size)
            arrays.append(arr)
        n = max(a.shape[0] for a in arrays)
        for a in arrays:
            if a.shape[0] not in (1, n):
                raise ValueError(f"{self.name}: inputs of {a.shape[0]} and {n} samples")
        return arrays, n

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """The outputs at N samples: one array (N, n_i) or (n_i,) per input (broadcast), one
        array (N, m_j) per output."""
        arrays, n = self._inputs(args)
        outs = [np.empty((n, m)) for m in self.size_out]
        for start in range(0, n, SAMPLES_PER_BLOCK):
            stop = min(start + SAMPLES_PER_BLOCK, n)
            block = [a if a.shape[0] == 1 else a[start:stop] for a in arrays]
            self._run(block, [o[start:stop] for o in outs], stop - start)
        return outs

    def _run(self, inputs: list[np.ndarray], outs: list[np.ndarray], n: int) -> None:
        w = np.empty((max(self.n_work, 1), n))  # the work vector, one row per slot
        with np.errstate(all="ignore"):
            for op, dst, arg in self.code:
                if op == ca.OP_CONST:
                    w[dst].fill(arg[0])
                elif op == ca.OP_INPUT:
                    w[dst] = inputs[arg[0]][:, arg[1]]
                elif op == ca.OP_OUTPUT:
                    outs[arg[0]][:, arg[1]] = w[dst]
                elif len(arg) == 1:
                    _UNARY[op](w[arg[0]], out=w[dst])
                else:
                    _BINARY[op](w[arg[0]], w[arg[1]], out=w[dst])

    def enclose(self, lower: list[np.ndarray], upper: list[np.ndarray]
                ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Enclosures of every output over N boxes of inputs.

        Parameters
        ----------
        lower, upper : list of numpy.ndarray
            Per input, the boxes' lower and upper ends, (N, n_i) or (n_i,) (broadcast).

        Returns
        -------
        tuple of lists of numpy.ndarray
            Per output, the lower and upper ends of its range over each box, (N, m_j);
            -inf / inf where the tape cannot bound it (a pole, a domain left, NaN); a
            domain left anywhere in the box leaves every result computed from it unbounded,
            even through a bounded function (``tanh(sqrt(t))`` over t in [-1, 1]).
        """
        lo_in, n = self._inputs(tuple(lower))
        hi_in, _ = self._inputs(tuple(upper))
        lo_out = [np.empty((n, m)) for m in self.size_out]
        hi_out = [np.empty((n, m)) for m in self.size_out]
        wl: list[np.ndarray] = [np.empty(0)] * max(self.n_work, 1)
        wh: list[np.ndarray] = [np.empty(0)] * max(self.n_work, 1)
        # where a value may be undefined (NaN) somewhere in the box: a later operation that
        # bounds its result (0 * x, tanh, sin) must not hide it
        wu: list[np.ndarray] = [np.zeros(n, dtype=bool)] * max(self.n_work, 1)
        undefined = [np.zeros((n, m), dtype=bool) for m in self.size_out]
        with np.errstate(all="ignore"):
            for op, dst, arg in self.code:
                if op == ca.OP_CONST:
                    wl[dst] = wh[dst] = np.full(n, arg[0])
                    wu[dst] = np.zeros(n, dtype=bool)
                elif op == ca.OP_INPUT:
                    wl[dst] = np.broadcast_to(lo_in[arg[0]][:, arg[1]], (n,))
                    wh[dst] = np.broadcast_to(hi_in[arg[0]][:, arg[1]], (n,))
                    wu[dst] = ~(wl[dst] <= wh[dst])
                elif op == ca.OP_OUTPUT:
                    lo_out[arg[0]][:, arg[1]] = wl[dst]
                    hi_out[arg[0]][:, arg[1]] = wh[dst]
                    undefined[arg[0]][:, arg[1]] = wu[dst]
                elif len(arg) == 1:
                    a_lo, a_hi = wl[arg[0]], wh[arg[0]]
                    wu[dst] = wu[arg[0]] | _undefined_unary(op, a_lo, a_hi)
                    wl[dst], wh[dst] = _interval_unary(op, a_lo, a_hi)
                else:
                    a, b = arg[0], arg[1]
                    wu[dst] = _undefined_binary(op, wl[a], wh[a], wl[b], wh[b], wu[a], wu[b])
                    wl[dst], wh[dst] = _interval_binary(op, wl[a], wh[a], wl[b], wh[b])
        for lo, hi, u in zip(lo_out, hi_out, undefined, strict=True):
            bad = u | ~(lo <= hi)  # NaN from an undefined operation
            lo[bad], hi[bad] = -np.inf, np.inf
        return lo_out, hi_out


def _undefined_unary(op: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Where a unary operation leaves its domain somewhere in [lo, hi] (its value NaN)."""
    if op in (ca.OP_SQRT, ca.OP_LOG):
        return ~(lo >= 0.0)
    if op in (ca.OP_ASIN, ca.OP_ACOS):
        return ~((lo >= -1.0) & (hi <= 1.0))
    return ~(lo <= hi)


def _undefined_binary(op: int, al, ah, bl, bh, ua, ub) -> np.ndarray:
    """Where a binary operation's value may be NaN over the boxes: an operand's NaN (fmin
    and fmax take the other operand's value then, as the compiled code and NumPy do), 0 / 0,
    a negative base to a power that may not be an integer."""
    if op in (ca.OP_FMIN, ca.OP_FMAX):
        return ua & ub
    out = ua | ub
    if op == ca.OP_DIV:
        out = out | ((al <= 0) & (ah >= 0) & (bl <= 0) & (bh >= 0))
    elif op in (ca.OP_POW, ca.OP_CONSTPOW):
        out = out | (~(al >= 0) & ~((bl == bh) & (np.round(bl) == bl)))
    return out


def _unbounded_where(bad: np.ndarray, lo: np.ndarray, hi: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    return np.where(bad, -np.inf, lo), np.where(bad, np.inf, hi)


def _contains(lo: np.ndarray, hi: np.ndarray, phase: float, period: float) -> np.ndarray:
    """True where [lo, hi] holds a point phase + k period (k integer)."""
    k = np.ceil((lo - phase) / period)
    return phase + k * period <= hi


def _sin_range(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.sin(lo), np.sin(hi)
    out_lo, out_hi = np.minimum(a, b), np.maximum(a, b)
    wide = ~((hi - lo) < 2 * _PI)
    out_hi = np.where(wide | _contains(lo, hi, _HALF_PI, 2 * _PI), 1.0, out_hi)
    out_lo = np.where(wide | _contains(lo, hi, -_HALF_PI, 2 * _PI), -1.0, out_lo)
    return out_lo, out_hi


def _square(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b = lo * lo, hi * hi
    straddle = (lo < 0) & (hi > 0)
    return np.where(straddle, 0.0, np.minimum(a, b)), np.maximum(a, b)


def _monotone(f: Callable, lo: np.ndarray, hi: np.ndarray, dom_lo: float = -np.inf,
              dom_hi: float = np.inf, increasing: bool = True) -> tuple[np.ndarray, np.ndarray]:
    a, b = f(lo), f(hi)
    out = (a, b) if increasing else (b, a)
    return _unbounded_where((lo < dom_lo) | (hi > dom_hi), *out)


def _interval_unary(op: int, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if op in _LOGICAL:
        return np.zeros_like(lo), np.ones_like(lo)
    if op == ca.OP_SIGN:
        return np.sign(lo), np.sign(hi)
    if op == ca.OP_NEG:
        return -hi, -lo
    if op == ca.OP_TWICE:
        return 2.0 * lo, 2.0 * hi
    if op == ca.OP_SQ:
        return _square(lo, hi)
    if op == ca.OP_FABS:
        a, b = np.abs(lo), np.abs(hi)
        straddle = (lo < 0) & (hi > 0)
        return np.where(straddle, 0.0, np.minimum(a, b)), np.maximum(a, b)
    if op == ca.OP_SIN:
        return _sin_range(lo, hi)
    if op == ca.OP_COS:
        return _sin_range(lo + _HALF_PI, hi + _HALF_PI)
    if op == ca.OP_TAN:
        pole = _contains(lo, hi, _HALF_PI, _PI) | ~((hi - lo) < _PI)
        return _unbounded_where(pole, np.tan(lo), np.tan(hi))
    if op == ca.OP_INV:
        return _interval_binary(ca.OP_DIV, np.ones_like(lo), np.ones_like(lo), lo, hi)
    monotone = {ca.OP_SQRT: (np.sqrt, 0.0, np.inf, True),
                ca.OP_ASIN: (np.arcsin, -1.0, 1.0, True),
                ca.OP_ACOS: (np.arccos, -1.0, 1.0, False),
                ca.OP_ATAN: (np.arctan, -np.inf, np.inf, True),
                ca.OP_TANH: (np.tanh, -np.inf, np.inf, True),
                ca.OP_EXP: (np.exp, -np.inf, np.inf, True),
                ca.OP_LOG: (np.log, 0.0, np.inf, True)}
    f, d_lo, d_hi, inc = monotone[op]
    out_lo, out_hi = _monotone(f, lo, hi, d_lo, d_hi, inc)
    if op == ca.OP_LOG:  # log(0) = -inf is a bound, not a failure
        out_lo = np.where(lo == 0.0, -np.inf, out_lo)
    return out_lo, out_hi


def _product(al, ah, bl, bh) -> tuple[np.ndarray, np.ndarray]:
    p = np.stack([al * bl, al * bh, ah * bl, ah * bh])
    p = np.where(np.isnan(p), 0.0, p)  # 0 * inf: the zero factor's value
    return p.min(axis=0), p.max(axis=0)


def _power(al, ah, bl, bh) -> tuple[np.ndarray, np.ndarray]:
    """x**y over boxes: exp(y log x) for x > 0; integer powers of any x; else unbounded."""
    out_lo = np.full(np.broadcast(al, bl).shape, -np.inf)
    out_hi = np.full_like(out_lo, np.inf)
    positive = al > 0
    if positive.any():
        ll, lh = np.log(np.where(positive, al, 1.0)), np.log(np.where(positive, ah, 1.0))
        el, eh = _product(ll, lh, bl, bh)
        out_lo = np.where(positive, np.exp(el), out_lo)
        out_hi = np.where(positive, np.exp(eh), out_hi)
    integer = (bl == bh) & (np.round(bl) == bl) & ~positive
    if integer.any():
        e = np.where(integer, bl, 1.0)
        a, b = _pow(al, e), _pow(ah, e)
        even = np.mod(e, 2) == 0
        straddle = (al < 0) & (ah > 0)
        lo_even = np.where(straddle, 0.0, np.minimum(a, b))
        lo_i = np.where(even, lo_even, np.minimum(a, b))
        hi_i = np.maximum(a, b)
        neg = e < 0
        pole = neg & (al <= 0) & (ah >= 0)
        lo_i, hi_i = np.where(pole, -np.inf, lo_i), np.where(pole, np.inf, hi_i)
        out_lo = np.where(integer, lo_i, out_lo)
        out_hi = np.where(integer, hi_i, out_hi)
    return out_lo, out_hi


def _atan2(yl, yh, xl, xh) -> tuple[np.ndarray, np.ndarray]:
    """atan2(y, x) over boxes: its corners, unless the box meets the origin or the cut
    along the negative x axis (then [-pi, pi])."""
    c = np.stack([np.arctan2(yl, xl), np.arctan2(yl, xh), np.arctan2(yh, xl),
                  np.arctan2(yh, xh)])
    cut = (xl <= 0) & (yl <= 0) & (yh >= 0)
    return np.where(cut, -_PI, c.min(axis=0)), np.where(cut, _PI, c.max(axis=0))


def _interval_binary(op: int, al, ah, bl, bh) -> tuple[np.ndarray, np.ndarray]:
    if op in _LOGICAL:
        return np.zeros_like(al), np.ones_like(al)
    if op == ca.OP_IF_ELSE_ZERO:  # c ? x : 0, over every c
        return np.fmin(bl, 0.0), np.fmax(bh, 0.0)
    if op == ca.OP_ADD:
        return al + bl, ah + bh
    if op == ca.OP_SUB:
        return al - bh, ah - bl
    if op == ca.OP_MUL:
        return _product(al, ah, bl, bh)
    if op == ca.OP_DIV:
        pole = (bl <= 0) & (bh >= 0)
        inv_l = np.where(pole, 1.0, 1.0 / np.where(pole, 1.0, bh))
        inv_h = np.where(pole, 1.0, 1.0 / np.where(pole, 1.0, bl))
        return _unbounded_where(pole, *_product(al, ah, inv_l, inv_h))
    if op == ca.OP_FMIN:
        return np.fmin(al, bl), np.fmin(ah, bh)
    if op == ca.OP_FMAX:
        return np.fmax(al, bl), np.fmax(ah, bh)
    if op == ca.OP_ATAN2:
        return _atan2(al, ah, bl, bh)
    return _power(al, ah, bl, bh)
