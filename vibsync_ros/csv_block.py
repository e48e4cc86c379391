"""CSV text of a block of numbers in compiled code, character for character what Python's "%.10g" writes.

vibsync-sim writes ~22 numbers per output sample; Python's float formatting (David Gay's
correctly rounded dtoa) costs about as much as the simulation itself. ``format_rows`` writes
a whole block in one numba call: each number is scaled by an exact power of ten to ten
significant digits and rounded half to even, which is Python's result whenever the scaled
value is not within ROUNDING_MARGIN of a rounding boundary (its float error is below 1e-6).
Numbers that are that close to a tie, or too large or small for two exact powers of ten,
are marked and formatted by Python itself (about one in 10^5), so the text is exact in every
case; test/test_sim_cli.py checks it against "%.10g" on a million numbers and on ties.
"""
from __future__ import annotations

import math

import numba
import numpy as np

FLOAT, INTEGER, LABEL = range(3)
"""Column kinds: "%.10g", "%d", a label chosen by the value (an index into ``labels``)."""

SIGNIFICANT_DIGITS = 10
_LARGEST, _SMALLEST = 10 ** SIGNIFICANT_DIGITS, 10 ** (SIGNIFICANT_DIGITS - 1)   # mantissa bounds
_LOG10_2 = math.log10(2.0)
ROUNDING_MARGIN = 1e-5
"""Distance [units of the last digit] from a rounding boundary below which Python formats the number."""

_MARK = 0                       # placeholder byte for a number that Python formats
_ZERO, _POINT, _MINUS, _PLUS, _E, _COMMA, _CR, _LF = b"0.-+e,\r\n"
_POWERS = np.array([10.0 ** k for k in range(23)])   # exact as floats
_FIELD_WIDTH = 26               # bytes enough for any field and its separator

_compile = numba.njit(cache=True, nogil=True)


def format_rows(values: np.ndarray, kinds, labels: tuple[str, ...] = ()) -> str:
    """The CSV lines ("\\r\\n"-terminated, as csv.writer) of the rows of ``values``, one kind per column."""
    values = np.ascontiguousarray(values, float)
    kinds = np.asarray(kinds, np.int64)
    width = max([len(label) for label in labels] + [1])
    label_bytes = np.zeros((max(len(labels), 1), width + 1), np.uint8)   # last column: the label's length
    for i, label in enumerate(labels):
        label_bytes[i, :len(label)] = np.frombuffer(label.encode("ascii"), np.uint8)
        label_bytes[i, -1] = len(label)
    out = np.empty(values.size * _FIELD_WIDTH + 2 * len(values), np.uint8)
    marked = np.empty((values.size, 2), np.int64)
    length, n_marked = _format(values, kinds, label_bytes, out, marked)
    text = out[:length].tobytes().decode("ascii")
    if not n_marked:
        return text
    parts = text.split(chr(_MARK))
    exact = [f"{values[row, column]:.10g}" for row, column in marked[:n_marked]]
    return "".join(part + number for part, number in zip(parts, exact)) + parts[-1]


@_compile
def _format(values, kinds, labels, out, marked):
    """Writes the rows into ``out``; returns (bytes written, numbers marked for Python in ``marked``)."""
    n, n_marked = 0, 0
    digits = np.empty(SIGNIFICANT_DIGITS, np.uint8)
    for row in range(values.shape[0]):
        for column in range(values.shape[1]):
            value, kind = values[row, column], kinds[column]
            if kind == LABEL:
                label = labels[int(value)]
                for i in range(label[-1]):
                    out[n + i] = label[i]
                n += label[-1]
            elif kind == INTEGER:
                n = _write_integer(out, n, int(value))
            else:
                end = _write_float(out, n, value, digits)
                if end:
                    n = end
                else:
                    out[n] = _MARK
                    n += 1
                    marked[n_marked, 0], marked[n_marked, 1] = row, column
                    n_marked += 1
            out[n] = _COMMA
            n += 1
        out[n - 1] = _CR
        out[n] = _LF
        n += 1
    return n, n_marked


@_compile
def _write_integer(out, n, value):
    if value < 0:
        out[n] = _MINUS
        n += 1
        value = -value
    width, rest = 1, value // 10
    while rest:
        width, rest = width + 1, rest // 10
    for i in range(width - 1, -1, -1):                  # the last digit first
        out[n + i] = _ZERO + value % 10
        value //= 10
    return n + width


@_compile
def _scaled(magnitude, exponent):
    """magnitude * 10^(SIGNIFICANT_DIGITS - 1 - exponent) with at most two exact powers of ten; nan if out of reach."""
    shift = SIGNIFICANT_DIGITS - 1 - exponent
    steps = abs(shift)
    if steps > 44:
        return math.nan
    first, second = min(steps, 22), max(steps - 22, 0)
    if shift >= 0:
        return magnitude * _POWERS[first] * _POWERS[second]
    return magnitude / _POWERS[first] / _POWERS[second]


@_compile
def _write_float(out, n, value, digits):
    """Writes "%.10g" % value at out[n:]; returns the new end, or 0 if Python must format it."""
    if math.isnan(value):
        return _write_text(out, n, "nan")
    if value < 0.0 or (value == 0.0 and math.copysign(1.0, value) < 0.0):
        out[n] = _MINUS
        n += 1
    magnitude = abs(value)
    if math.isinf(magnitude):
        return _write_text(out, n, "inf")
    if magnitude == 0.0:
        out[n] = _ZERO
        return n + 1
    exponent = int(math.floor((math.frexp(magnitude)[1] - 1) * _LOG10_2))   # within one of log10 (fixed below)
    scaled = _scaled(magnitude, exponent)
    if scaled >= _LARGEST:                              # log10 rounded up across a power of ten
        exponent += 1
        scaled = _scaled(magnitude, exponent)
    elif scaled < _SMALLEST:
        exponent -= 1
        scaled = _scaled(magnitude, exponent)
    if math.isnan(scaled):
        return 0
    whole = math.floor(scaled)
    fraction = scaled - whole                           # exact: scaled < 2^34
    if abs(fraction - 0.5) < ROUNDING_MARGIN:
        return 0
    mantissa = np.uint64(whole) + np.uint64(fraction > 0.5)
    if mantissa == _LARGEST:                            # rounded up to the next power of ten
        mantissa, exponent = np.uint64(_SMALLEST), exponent + 1
    for i in range(SIGNIFICANT_DIGITS - 1, -1, -1):     # unsigned: division by ten without sign fix-ups
        digits[i] = mantissa % np.uint64(10)
        mantissa //= np.uint64(10)
    used = SIGNIFICANT_DIGITS
    while used > 1 and digits[used - 1] == 0:           # %g drops trailing zeros
        used -= 1
    if -4 <= exponent < SIGNIFICANT_DIGITS:
        return _write_fixed(out, n, digits, used, exponent)
    return _write_exponential(out, n, digits, used, exponent)


@_compile
def _write_fixed(out, n, digits, used, exponent):
    if exponent < 0:                                    # 0.000ddd
        out[n] = _ZERO
        out[n + 1] = _POINT
        n += 2
        for _ in range(-exponent - 1):
            out[n] = _ZERO
            n += 1
        for i in range(used):
            out[n] = _ZERO + digits[i]
            n += 1
        return n
    for i in range(exponent + 1):                       # the integer part, padded with the zeros dropped
        out[n] = _ZERO + (digits[i] if i < used else 0)
        n += 1
    if used > exponent + 1:
        out[n] = _POINT
        n += 1
        for i in range(exponent + 1, used):
            out[n] = _ZERO + digits[i]
            n += 1
    return n


@_compile
def _write_exponential(out, n, digits, used, exponent):
    out[n] = _ZERO + digits[0]
    n += 1
    if used > 1:
        out[n] = _POINT
        n += 1
        for i in range(1, used):
            out[n] = _ZERO + digits[i]
            n += 1
    out[n] = _E
    out[n + 1] = _MINUS if exponent < 0 else _PLUS
    n += 2
    if abs(exponent) < 10:
        out[n] = _ZERO
        n += 1
    return _write_integer(out, n, abs(exponent))


@_compile
def _write_text(out, n, text):
    for character in text:
        out[n] = ord(character)
        n += 1
    return n
