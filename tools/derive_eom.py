"""Generate vibsync_ros/model/closed_form.py: the full model's right-hand side in closed form.

The equations are those of tools/lagrangian.py (eq 2.8 formed by sympy from the Lagrangian of
eqs 2.1-2.10), written in the packed parameters of ``equations.pack``. Structure used for speed:

* the rotor block of M(q) is diagonal and constant, d = J_w + m_w e^2 (asserted here);
* so u' follows from the 6x6 Schur complement onto the body coordinates,
      S = M_bb - M_br D^-1 M_rb,   S a_b = f_b - M_br D^-1 f_r,   a_r = D^-1 (f_r - M_rb a_b),
  solved by block elimination (S is symmetric positive definite; z couples to neither x, y nor
  the rotors): the x-y pair and z in closed form, the rotations' 3x3 Schur complement by its
  cofactors, which keeps the chain of dependent operations short;
* common subexpressions of M and f are computed once (sympy.cse).

The generated function is plain Python on floats (no arrays inside), so numba compiles it
to straight-line code (vibsync_ros/model/fast.py). test/test_fast_path.py checks that the
committed file is what this script writes.

Usage: python tools/derive_eom.py [--check]
"""
from __future__ import annotations

import itertools
import sys
from pathlib import Path

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))
import lagrangian  # noqa: E402

from vibsync_ros.model import equations as eq  # noqa: E402

TARGET = ROOT / "vibsync_ros" / "model" / "closed_form.py"
COORDINATE_NAMES = ("x_c", "y_c", "z_c", "psi", "theta", "phi", "phi1", "phi2")
RATE_NAMES = tuple("d" + name for name in COORDINATE_NAMES)
BODY = range(6)
ROTORS = (eq.PHI1, eq.PHI2)
BODY_SUFFIXES = ("x", "y", "z", "psi", "theta", "phi")
# lagrangian.py parameter symbol -> index into equations.pack()
PACKED_INDEX = {
    "m_k": eq.P_M_K, "m_w": eq.P_M_W, "J_X": eq.P_J_X, "J_Y": eq.P_J_Y, "J_eta": eq.P_J_Z, "J_w": eq.P_J_W,
    "e": eq.P_E, "xi10": eq.P_XI10, "zeta10": eq.P_ZETA10, "eta10": eq.P_ETA10, "b_w": eq.P_FRICTION,
    **{f"k_{s}": eq.P_K.start + i for i, s in enumerate(BODY_SUFFIXES)},
    **{f"b_{s}": eq.P_B.start + i for i, s in enumerate(BODY_SUFFIXES)},
}
TORQUE_NAMES = {"M_1": "torque1", "M_2": "torque2"}


def packed_equations():
    """(M, f) of lagrangian.py in the packed parameters and readable coordinate names.

    pack() holds J_X = J_zeta + 2 J_xy and J_Y = J_xi + 2 J_xy (eq 2.7: the rotors' transverse
    inertia turns with the body), so J_xy must drop out.
    """
    M, f, _, _, qs, us = lagrangian.equations()
    _, _, par = lagrangian.symbols()
    J_X, J_Y = sp.symbols("J_X J_Y")
    rename = {par["J_zeta"]: J_X - 2 * par["J_xy"], par["J_xi"]: J_Y - 2 * par["J_xy"]}
    rename.update({s: sp.Symbol(n) for s, n in zip(qs, COORDINATE_NAMES)})
    rename.update({s: sp.Symbol(n) for s, n in zip(us, RATE_NAMES)})
    rename.update({par[k]: sp.Symbol(v) for k, v in TORQUE_NAMES.items()})
    sin_squared = {sp.sin(sp.Symbol(n)) ** 2: 1 - sp.cos(sp.Symbol(n)) ** 2 for n in ("phi1", "phi2")}
    tidy = lambda x: sp.expand(sp.expand(x.xreplace(rename)).subs(sin_squared))  # noqa: E731
    M, f = M.applyfunc(tidy), f.applyfunc(tidy)
    rates = [sp.Symbol(n) for n in RATE_NAMES]
    velocity_monomials = [a * b for a, b in itertools.combinations_with_replacement(rates, 2)] + rates
    f = f.applyfunc(lambda x: sp.collect(x, velocity_monomials))  # fewer operations after cse
    if par["J_xy"] in M.free_symbols | f.free_symbols:
        raise AssertionError("J_xy did not drop out: the packed inertias do not match the Lagrangian")
    coordinates = {sp.Symbol(n) for n in COORDINATE_NAMES}
    for r in ROTORS:
        if M[r, ROTORS[0] + ROTORS[1] - r] != 0 or M[r, r].free_symbols & coordinates:
            raise AssertionError("the rotor block of M is not diagonal and constant")
    return M, f


class _Code:
    """Straight-line code in which a variable may be structurally zero (None): zero terms are left out."""

    def __init__(self):
        self.lines: list[str] = []

    def let(self, name: str, plus=(), minus=(), scale: str | None = None) -> str | None:
        """name = (sum of plus products - sum of minus products) * scale; None (nothing emitted) if it is zero.

        Each product is a tuple of variable names; a product with a zero (None) factor is dropped.
        """
        text = lambda product: "*".join(product)  # noqa: E731
        kept_plus = [text(f) for f in plus if all(f)]
        kept_minus = [text(f) for f in minus if all(f)]
        if not kept_plus and not kept_minus:
            return None
        expression = " + ".join(kept_plus) if kept_plus else "-" + kept_minus.pop(0)
        expression += "".join(f" - {term}" for term in kept_minus)
        if scale:
            expression = f"({expression})*{scale}" if len(kept_plus) + len(kept_minus) > 1 else f"{expression}*{scale}"
        self.lines.append(f"{name} = {expression}")
        return name


TRANSLATIONS, ROTATIONS = (0, 1, 2), (3, 4, 5)


def _solve_lines(m: dict, fn: dict) -> list[str]:
    """u' from M u' = f, unrolled; m[i, j] and fn[i] name the entries of M and f (None: zero).

    Schur complement onto the body, S a_b = b; then block elimination with a short dependency
    chain: the translations' block (x-y pair, z alone) inverted in closed form, the rotations'
    3x3 Schur complement R by its cofactors, then back to the translations and the rotors.
    """
    if any(m[i, j] for i, j in ((0, 2), (1, 2))) or any(m[2, r] for r in ROTORS):
        raise AssertionError("z is expected to couple neither to x, y nor to the rotor angles in M")
    code = _Code()
    inv_d = {}
    for r in ROTORS:
        code.lines.append(f"inv_d{r} = 1.0 / {m[r, r]}")
        inv_d[r] = f"inv_d{r}"
    g = {(i, r): code.let(f"g{i}_{r}", [(m[i, r], inv_d[r])]) for i in BODY for r in ROTORS}
    s, b = {}, {}
    for i in BODY:
        for j in range(i, 6):
            s[i, j] = s[j, i] = code.let(f"s{i}_{j}", [(m[i, j],)], [(g[i, r], m[j, r]) for r in ROTORS])
        b[i] = code.let(f"b{i}", [(fn[i],)], [(g[i, r], fn[r]) for r in ROTORS])
    # translations: T = [[s00, s01, 0], [s01, s11, 0], [0, 0, s22]]; w = T^-1 S_tr, c = T^-1 b_t
    code.lines.append("inv_det_xy = 1.0 / (s0_0*s1_1 - s0_1*s0_1)")
    code.lines.append("inv_s2_2 = 1.0 / s2_2")

    def apply_translation_inverse(prefix: str, column) -> dict:
        return {0: code.let(f"{prefix}0", [("s1_1", column(0))], [("s0_1", column(1))], "inv_det_xy"),
                1: code.let(f"{prefix}1", [("s0_0", column(1))], [("s0_1", column(0))], "inv_det_xy"),
                2: code.let(f"{prefix}2", [(column(2), "inv_s2_2")])}

    w = {j: apply_translation_inverse(f"w{j}_", lambda i, j=j: s[i, j]) for j in ROTATIONS}
    c = apply_translation_inverse("c", lambda i: b[i])
    # rotations: R = S_rr - S_rt w, h = b_r - S_rt c
    r_, h = {}, {}
    for j in ROTATIONS:
        for k in range(j, 6):
            r_[j, k] = r_[k, j] = code.let(f"r{j}_{k}", [(s[j, k],)], [(s[i, j], w[k][i]) for i in TRANSLATIONS])
        h[j] = code.let(f"h{j}", [(b[j],)], [(s[i, j], c[i]) for i in TRANSLATIONS])
    # adjugate of the symmetric 3x3 R
    p0, p1, p2 = ROTATIONS
    k = {}
    for (i, j), (plus, minus) in {
            (p0, p0): ((p1, p1, p2, p2), (p1, p2, p1, p2)), (p0, p1): ((p0, p2, p1, p2), (p0, p1, p2, p2)),
            (p0, p2): ((p0, p1, p1, p2), (p0, p2, p1, p1)), (p1, p1): ((p0, p0, p2, p2), (p0, p2, p0, p2)),
            (p1, p2): ((p0, p1, p0, p2), (p0, p0, p1, p2)), (p2, p2): ((p0, p0, p1, p1), (p0, p1, p0, p1))}.items():
        k[i, j] = k[j, i] = code.let(f"k{i}_{j}", [(r_[plus[:2]], r_[plus[2:]])], [(r_[minus[:2]], r_[minus[2:]])])
    code.lines.append("inv_det_r = 1.0 / (" + " + ".join(f"{r_[p0, j]}*{k[p0, j]}" for j in ROTATIONS) + ")")
    a = {}
    for i in ROTATIONS:
        a[i] = code.let(f"a{i}", [(k[i, j], h[j]) for j in ROTATIONS], scale="inv_det_r")
    for i in TRANSLATIONS:
        a[i] = code.let(f"a{i}", [(c[i],)], [(w[j][i], a[j]) for j in ROTATIONS])
    for r in ROTORS:
        a[r] = code.let(f"a{r}", [(fn[r],)], [(m[i, r], a[i]) for i in BODY], scale=inv_d[r])
    code.lines += [f"a{i} = 0.0" for i in range(8) if a[i] is None]
    return code.lines


def generate() -> str:
    """The source text of closed_form.py."""
    M, f = packed_equations()
    entries = [(("m", i, j), M[i, j]) for i in range(8) for j in range(i, 8) if M[i, j] != 0]
    entries += [(("f", i), f[i]) for i in range(8) if f[i] != 0]
    printer = PythonCodePrinter({"fully_qualified_modules": True, "standard": "python3"})
    replacements, reduced = sp.cse([expr for _, expr in entries], symbols=sp.numbered_symbols("t"), order="none")
    body = [f"{s} = {printer.doprint(x)}" for s, x in replacements]
    m, fn = {}, {}
    for (key, _), expr in zip(entries, reduced):
        name = f"m{key[1]}_{key[2]}" if key[0] == "m" else f"f{key[1]}"
        body.append(f"{name} = {printer.doprint(expr)}")
        if key[0] == "m":
            m[key[1], key[2]] = name
        else:
            fn[key[1]] = name
    m = {(i, j): m.get((min(i, j), max(i, j))) for i in range(8) for j in range(8)}
    body += _solve_lines(m, {i: fn.get(i) for i in range(8)})
    body += [f"out[{i}] = {rate}" for i, rate in enumerate(RATE_NAMES)]
    body += [f"out[{8 + i}] = a{i}" for i in range(8)]
    used = sorted(PACKED_INDEX, key=PACKED_INDEX.get)
    reads = [f"{n} = y[{i}]" for i, n in enumerate(COORDINATE_NAMES + RATE_NAMES)]
    reads += [f"{n} = p[{PACKED_INDEX[n]}]" for n in used]
    code = "\n".join("    " + line for line in reads + body)
    return HEADER + code + "\n"


HEADER = '''"""Closed-form right-hand side of the full model. GENERATED by tools/derive_eom.py: do not edit.

The equations of tools/lagrangian.py (eq 2.8 from the Lagrangian of eqs 2.1-2.10) in the
packed parameters of equations.pack(): M(q) from its common subexpressions, u' from the
Schur complement onto the six body coordinates (the rotor block of M is J_w + m_w e^2 on
the diagonal) and block elimination in closed form. Plain Python on floats: fast.py compiles it.
"""
import math


def state_derivative(y, torque1, torque2, p, out):
    """out[:] = dy/dt of y = (q, u) (16 values) with rotor torques Q_phi_i = M_el_i - M_load_i [N m]."""
'''


def main(argv: list[str]) -> int:
    text = generate()
    if "--check" in argv:
        current = TARGET.read_text() if TARGET.exists() else ""
        print("up to date" if current == text else f"{TARGET} is out of date: run tools/derive_eom.py")
        return 0 if current == text else 1
    TARGET.write_text(text)
    print(f"wrote {TARGET}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
