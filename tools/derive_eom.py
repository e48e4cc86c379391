"""Generate vibsync_ros/model/closed_form.py: the full model's right-hand side in closed form.

The equations are those of tools/lagrangian.py in its body-axis form (Kirchhoff's equations of the
Lagrangian of eqs 2.1, 2.2, 2.5, 2.6: the exact rotation), written in the packed parameters of
``equations.pack``. Structure used for speed:

* the rotation enters only through R (eq 2.2) and E (eq 2.6): the suspension's force and moment
  are turned into body axes first (F = R^T Q_r, M = E^-T Q_a), then the body-axis unknowns
  X = (a, omega', phi1'', phi2'') solve N(phi1, phi2) X = b, and at the end r_C'' = R a and
  (Psi'', theta'', phi'') = E^-1 (omega' - E' (Psi', theta', phi'));
* the rotor block of N is diagonal and constant, d_i = J_w + m_w_i e^2 (asserted here);
* so X follows from the 6x6 Schur complement onto the body,
      S = N_bb - N_br D^-1 N_rb,   S X_b = b_b - N_br D^-1 b_r,   X_r = D^-1 (b_r - N_rb X_b),
  solved by block elimination (S is symmetric positive definite; the body-axis z acceleration couples
  to neither x, y nor the rotors): the x-y pair and z in closed form, the rotations' 3x3 Schur
  complement by its cofactors, which keeps the chain of dependent operations short;
* common subexpressions are computed once (sympy.cse).

The generated function is plain Python on floats (no arrays inside), so numba compiles it
to straight-line code (vibsync_ros/model/fast.py). test/test_fast_path.py checks that the
committed file is what this script writes and that it agrees with the reference path
(equations.py: Lagrange's equations in the coordinates of eq 2.8).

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
    "m_k": eq.P_M_K, "m_w1": eq.P_M_W.start, "m_w2": eq.P_M_W.start + 1, "J_X": eq.P_J_X, "J_Y": eq.P_J_Y,
    "J_eta": eq.P_J_Z, "J_w": eq.P_J_W, "e": eq.P_E, "xi10": eq.P_XI10, "zeta10": eq.P_ZETA10, "eta10": eq.P_ETA10,
    "b_w1": eq.P_FRICTION.start, "b_w2": eq.P_FRICTION.start + 1,
    **{f"k_{s}": eq.P_K.start + i for i, s in enumerate(BODY_SUFFIXES)},
    **{f"b_{s}": eq.P_B.start + i for i, s in enumerate(BODY_SUFFIXES)},
}
TORQUE_NAMES = {"M_1": "torque1", "M_2": "torque2"}
# Body-axis unknowns in the order of the solve: a (x, y, z), then omega' about z, y, x (the axes of
# Psi, theta, phi, as in eq 2.8's order), then the rotors.
SOLVE_ORDER = (0, 1, 2, 5, 4, 3, 6, 7)
TRIG = {name: (sp.Symbol("s_" + name), sp.Symbol("c_" + name)) for name in ("psi", "theta", "phi", "phi1", "phi2")}
INV_C_THETA = sp.Symbol("inv_c_theta")


def _trig_symbols(expr):
    """sin/cos of the coordinates as the symbols s_<name>, c_<name> that the generated code computes once."""
    return expr.xreplace({f(sp.Symbol(n)): t for n, (s, c) in TRIG.items() for f, t in ((sp.sin, s), (sp.cos, c))})


def _rate_matrices():
    """E of eq 2.6 (omega = E (Psi', theta', phi')), its inverse (checked) and E^-1 E' (Psi', theta', phi')."""
    psi, theta, phi = (sp.Symbol(n) for n in ("psi", "theta", "phi"))
    rates = sp.Matrix([sp.Symbol(n) for n in RATE_NAMES[3:6]])
    E = lagrangian.body_rates(theta, phi, *rates).jacobian(rates)
    s_t, c_t, s_p, c_p = sp.sin(theta), sp.cos(theta), sp.sin(phi), sp.cos(phi)
    inverse = sp.Matrix([[0, s_p / c_t, c_p / c_t], [0, c_p, -s_p], [1, s_p * s_t / c_t, c_p * s_t / c_t]])
    if sp.simplify(E * inverse) != sp.eye(3):
        raise AssertionError("E^-1 is not the inverse of eq 2.6's E")
    E_dot_rates = sum((sp.diff(E, c) * r for c, r in zip((psi, theta, phi), rates)), sp.zeros(3)) * rates
    inverse_E_dot_rates = sp.simplify(inverse * E_dot_rates)
    plain = lambda m: m.applyfunc(lambda x: _trig_symbols(sp.expand(x).xreplace({1 / c_t: INV_C_THETA})))  # noqa: E731
    return plain(E), plain(inverse), plain(inverse_E_dot_rates)


def frame_expressions():
    """[(name, expression)] of R, omega and the suspension's force and moment in body axes (eqs 2.5, 2.10).

    F = R^T Q_r, M = E^-T Q_a: the generalized forces -k q - b q' of the translations and the
    rotations, as a force and a moment with the same virtual work.
    """
    E, inverse, _ = _rate_matrices()
    coordinates = [sp.Symbol(n) for n in COORDINATE_NAMES[:6]]
    rates = [sp.Symbol(n) for n in RATE_NAMES[:6]]
    forces = [-sp.Symbol(f"k_{s}") * c - sp.Symbol(f"b_{s}") * r for s, c, r in zip(BODY_SUFFIXES, coordinates, rates)]
    R = _trig_symbols(lagrangian.rotation(*coordinates[3:6]))
    R_names = sp.Matrix(3, 3, lambda i, j: sp.Symbol(f"r{i}_{j}"))
    rows = [(f"r{i}_{j}", R[i, j]) for i in range(3) for j in range(3)]
    rows += [(f"omega_{a}", x) for a, x in zip("xyz", E * sp.Matrix(rates[3:]))]
    rows += [(f"F_{a}", x) for a, x in zip("xyz", R_names.T * sp.Matrix(forces[:3]))]
    rows += [(f"M_{a}", sp.expand(x)) for a, x in zip("xyz", inverse.T * sp.Matrix(forces[3:]))]
    return rows


def coordinate_accelerations():
    """[(out index, expression)]: r_C'' = R a, (Psi'', theta'', phi'') = E^-1 (omega' - E' rates), phi_i''."""
    _, inverse, inverse_E_dot_rates = _rate_matrices()
    omega_dot = sp.Matrix([sp.Symbol(f"a{SOLVE_ORDER.index(i)}") for i in (3, 4, 5)])  # about x, y, z
    R_names = sp.Matrix(3, 3, lambda i, j: sp.Symbol(f"r{i}_{j}"))
    rows = list(enumerate(R_names * sp.Matrix([sp.Symbol(f"a{i}") for i in range(3)]), start=8))
    rows += list(enumerate((sp.expand(x) for x in inverse * omega_dot - inverse_E_dot_rates), start=11))
    return rows + [(8 + r, sp.Symbol(f"a{r}")) for r in ROTORS]


def packed_equations():
    """(N, b) of lagrangian.body_frame_equations in the packed parameters, in the solve order.

    pack() holds J_X = J_zeta + 2 J_xy and J_Y = J_xi + 2 J_xy (the rotors' transverse inertia turns
    with the body), so J_xy must drop out.
    """
    N, b, sym = lagrangian.body_frame_equations()
    _, _, par = lagrangian.symbols()
    J_X, J_Y = sp.symbols("J_X J_Y")
    rename = {par["J_zeta"]: J_X - 2 * par["J_xy"], par["J_xi"]: J_Y - 2 * par["J_xy"]}
    rename.update({par[k]: sp.Symbol(v) for k, v in TORQUE_NAMES.items()})
    rates = [sp.Symbol(n) for n in ("omega_x", "omega_y", "omega_z", "dphi1", "dphi2")]
    velocity_monomials = [a * b for a, b in itertools.combinations_with_replacement(rates, 2)] + rates
    sin_squared = {TRIG[n][0] ** 2: 1 - TRIG[n][1] ** 2 for n in ("phi1", "phi2")}
    tidy = lambda x: sp.expand(_trig_symbols(sp.expand(x.xreplace(rename))).subs(sin_squared))  # noqa: E731
    N = sp.Matrix(8, 8, lambda i, j: tidy(N[SOLVE_ORDER[i], SOLVE_ORDER[j]]))
    b = sp.Matrix([sp.collect(tidy(b[i]), velocity_monomials) for i in SOLVE_ORDER])  # fewer operations after cse
    if par["J_xy"] in N.free_symbols | b.free_symbols:
        raise AssertionError("J_xy did not drop out: the packed inertias do not match the Lagrangian")
    for r in ROTORS:
        constants = {sp.Symbol(n) for n in ("J_w", "e", "m_w1", "m_w2")}
        if N[r, ROTORS[0] + ROTORS[1] - r] != 0 or N[r, r].free_symbols - constants:
            raise AssertionError("the rotor block of N is not diagonal and constant")
    return N, b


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


def _assignments(rows, printer, temporaries) -> list[str]:
    """name = expression lines for [(name, expression)], common subexpressions first."""
    replacements, reduced = sp.cse([x for _, x in rows], symbols=temporaries, order="none")
    return ([f"{s} = {printer.doprint(x)}" for s, x in replacements]
            + [f"{name} = {printer.doprint(x)}" for (name, _), x in zip(rows, reduced)])


def generate() -> str:
    """The source text of closed_form.py."""
    N, b = packed_equations()
    printer = PythonCodePrinter({"fully_qualified_modules": True, "standard": "python3"})
    temporaries = sp.numbered_symbols("t")
    trig = [f"{s} = math.sin({n})\n    {c} = math.cos({n})" for n, (s, c) in TRIG.items()]
    body = trig + [f"{INV_C_THETA} = 1.0 / c_theta"]
    body += _assignments(frame_expressions(), printer, temporaries)
    entries = [(f"m{i}_{j}", N[i, j]) for i in range(8) for j in range(i, 8) if N[i, j] != 0]
    entries += [(f"f{i}", b[i]) for i in range(8) if b[i] != 0]
    body += _assignments(entries, printer, temporaries)
    m = {(i, j): f"m{min(i, j)}_{max(i, j)}" if N[i, j] != 0 else None for i in range(8) for j in range(8)}
    body += _solve_lines(m, {i: f"f{i}" if b[i] != 0 else None for i in range(8)})
    body += _assignments([(f"out[{i}]", x) for i, x in coordinate_accelerations()], printer, temporaries)
    body += [f"out[{i}] = {rate}" for i, rate in enumerate(RATE_NAMES)]
    used = sorted(PACKED_INDEX, key=PACKED_INDEX.get)
    reads = [f"{n} = y[{i}]" for i, n in enumerate(COORDINATE_NAMES + RATE_NAMES)]
    reads += [f"{n} = p[{PACKED_INDEX[n]}]" for n in used]
    code = "\n".join("    " + line for line in reads + body)
    return HEADER + code + "\n"


HEADER = '''"""Closed-form right-hand side of the full model. GENERATED by tools/derive_eom.py: do not edit.

The equations of tools/lagrangian.py in body axes (Kirchhoff's equations of the Lagrangian of
eqs 2.1, 2.2, 2.5, 2.6, exact in the rotation) in the packed parameters of equations.pack():
the suspension's force and moment turned into body axes, N(phi1, phi2) X = b for the body-axis
accelerations X solved by the Schur complement onto the body (the rotor block of N is
J_w + m_w_i e^2 on the diagonal) and block elimination in closed form, then the coordinate
accelerations r_C'' = R a and E^-1 (omega' - E' rates). Plain Python on floats: fast.py compiles it.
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
