"""numba kernel behind :func:`granflow.reading.parse_block`: rows of whitespace-separated
numbers (a LAMMPS ``ITEM: ATOMS`` block, a MercuryDPM ``.data`` frame), parsed in bulk from bytes.

One pass over the bytes: each token is split and converted at once. Numbers with a mantissa
below 2^53 and a decimal exponent within ±22 (everything LAMMPS writes with its default
``%g`` and any format up to 15 significant digits) take Clinger's fast path: one correctly
rounded multiply or divide, exact to the last bit like ``float()``. Anything else (17-digit
round-trip output, ``nan``, ``inf``, huge exponents) goes to the C library's ``strtod``, which is
correctly rounded too, so every parsed value equals Python's ``float(token)`` bit for bit.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

NUMBA_FLAGS = {"cache": True, "nogil": True}

# status codes returned by parse_rows (granflow.reading.RowStatus names them)
OK, TOO_FEW_TOKENS, TOO_MANY_TOKENS, BAD_NUMBER, TOO_FEW_ROWS, TRAILING_TEXT = 0, 1, 2, 3, 4, 5

POW10 = np.array([10.0**k for k in range(23)])
_MAX_EXACT = 2**53
SCRATCH = 1024  # longest token handed to strtod (a %f of 1e308 has 313 characters)


@intrinsic
def _c_strtod(typingctx, ptr, endptr):
    """double strtod(const char *ptr, char **endptr), linked from the C library (an intrinsic
    rather than ctypes so that the kernel can be cached)."""
    sig = types.float64(types.intp, types.intp)

    def codegen(context, builder, signature, args):
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.DoubleType(), [i8p, i8p.as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "strtod")
        return builder.call(
            fn, [builder.inttoptr(args[0], i8p), builder.inttoptr(args[1], i8p.as_pointer())]
        )

    return sig, codegen


@njit(**NUMBA_FLAGS)
def _slow_float(buf, start, end, scratch, endp):
    """strtod on a NUL-terminated copy of buf[start:end]: (ok, value)."""
    n = end - start
    if n >= scratch.size:
        return False, 0.0
    for i in range(n):
        scratch[i] = buf[start + i]
    scratch[n] = 0
    base = scratch.ctypes.data
    value = _c_strtod(base, endp.ctypes.data)
    return endp[0] - base == n, value


@njit(**NUMBA_FLAGS)
def parse_rows(buf, n_rows, n_cols, col_map, out, pow10, scratch, endp, check_trailing):
    """Parse ``n_rows`` lines of ``n_cols`` whitespace-separated numbers from ``buf`` (uint8).

    Column c goes to ``out[:, col_map[c]]``, or is skipped unparsed when ``col_map[c] < 0``.
    Returns (status, row, column, byte offset) of the first problem, or (OK, n_rows, 0, offset
    after the rows' final newline; ``buf.size + 1`` when the last row ends the buffer without
    one). With ``check_trailing``, text after the rows must be whitespace.
    """
    pos = 0
    n = buf.size
    for r in range(n_rows):
        c = 0
        while True:
            while pos < n and (buf[pos] == 32 or buf[pos] == 9 or buf[pos] == 13):
                pos += 1
            if pos >= n or buf[pos] == 10:
                break
            start = pos
            if c >= n_cols:
                return TOO_MANY_TOKENS, r, c, start
            j = col_map[c]
            c += 1
            if j < 0:
                while pos < n and buf[pos] > 32:
                    pos += 1
                continue
            # fast path, one pass: sign, digits, '.', digits, exponent
            neg = False
            b = buf[pos]
            if b == 45 or b == 43:
                neg = b == 45
                pos += 1
            # digits: mant may wrap past 18 digits, but then the token goes to strtod
            mant = 0
            first_digit = pos
            while pos < n:
                d = np.int64(buf[pos]) - 48
                if d < 0 or d > 9:
                    break
                mant = mant * 10 + d
                pos += 1
            digits = pos - first_digit
            exp10 = 0
            if pos < n and buf[pos] == 46:
                pos += 1
                first_frac = pos
                while pos < n:
                    d = np.int64(buf[pos]) - 48
                    if d < 0 or d > 9:
                        break
                    mant = mant * 10 + d
                    pos += 1
                digits += pos - first_frac
                exp10 = first_frac - pos
            seen = digits > 0
            simple = digits <= 18
            if pos < n and (buf[pos] == 101 or buf[pos] == 69):
                pos += 1
                eneg = False
                if pos < n and (buf[pos] == 45 or buf[pos] == 43):
                    eneg = buf[pos] == 45
                    pos += 1
                e = 0
                any_e = False
                while pos < n:
                    d = np.int64(buf[pos]) - 48
                    if d < 0 or d > 9:
                        break
                    any_e = True
                    if e < 100000:
                        e = e * 10 + d
                    pos += 1
                simple = simple and any_e
                exp10 += -e if eneg else e
            if pos < n and buf[pos] > 32:  # not a plain number: nan, inf, or garbage
                simple = False
                while pos < n and buf[pos] > 32:
                    pos += 1
            if simple and seen and mant <= _MAX_EXACT and -22 <= exp10 <= 22:
                value = float(mant)
                if exp10 >= 0:
                    value = value * pow10[exp10]
                else:
                    value = value / pow10[-exp10]
                out[r, j] = -value if neg else value
            else:
                ok, value = _slow_float(buf, start, pos, scratch, endp)
                if not ok:
                    return BAD_NUMBER, r, c - 1, start
                out[r, j] = value
        if c < n_cols:
            if pos >= n and c == 0:
                return TOO_FEW_ROWS, r, 0, pos
            return TOO_FEW_TOKENS, r, c, pos
        pos += 1  # the newline
    if not check_trailing:
        # pos == n + 1 means the last row ran into the end of the buffer without a newline
        return OK, n_rows, 0, pos
    while pos < n:
        if buf[pos] > 32:
            return TRAILING_TEXT, n_rows, 0, pos
        pos += 1
    return OK, n_rows, 0, pos
