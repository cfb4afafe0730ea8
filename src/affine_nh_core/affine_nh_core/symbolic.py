"""Symbolic derivation of a system file (sympy) and its code generation to plain Python.

From the file's entries (see docs/systems.md):

    M_ij = d^2 T / dq'_i dq'_j,  V_kj = sum_i Gamma_kji q'_i (Christoffel), G = dU/dq     (1)
    constraint c_i(q, q') = 0 affine in q':  J^T_ij = dc_i/dq'_j,  A_i = -c_i(q, 0)        (2)
    S with J^T S = 0 (given, from chosen coordinates, or a null-space basis),              (3)
    eta with J^T eta = A (given, else the minimum-norm J (J^T J)^-1 A)                     (7)
    S' = sum_j dS/dq_j q'_j,  eta' likewise;  S1 = (S^T S)^-1 S^T

and the reduced quantities of eq. (8) the plant and the controller evaluate.  Every function is
printed with sympy's Python printer after common-subexpression elimination (what lambdify does),
once for floats (math) and once for arrays over runs (numpy); affine_nh_core.system_file caches the
text and compiles it.  This module is imported only on a cache miss.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from .errors import SystemFileError
from .expressions import ExpressionError, check_name, parse_equation, parse_expression

TOP_LEVEL_KEYS = ("format", "name", "description", "coordinates", "parameters", "kinetic_energy",
                  "potential_energy", "mass_matrix", "velocity_matrix", "gravity", "constraints", "multipliers",
                  "inputs", "input_matrix", "z", "eta", "pose")
HEADING_NAMES = ("theta", "psi", "yaw", "phi")
FORMAT = "affine_nh_system/1"


class _Reader:
    """Reads and checks the entries of one file; every error names the file and the entry."""

    def __init__(self, spec: Any, path: str):
        self.path = path
        if not isinstance(spec, Mapping):
            self.fail("<top level>", f"must be a mapping of entries ({', '.join(TOP_LEVEL_KEYS)})")
        unknown = [str(k) for k in spec if k not in TOP_LEVEL_KEYS]
        if unknown:
            self.fail(unknown[0], f"unknown entry (known: {', '.join(TOP_LEVEL_KEYS)})")
        if spec.get("format", FORMAT) != FORMAT:
            self.fail("format", f"must be {FORMAT!r}, got {spec.get('format')!r}")
        self.spec = spec

    def fail(self, entry: str, message: str):
        raise SystemFileError(self.path, entry, message)

    def named_list(self, entry: str, required: bool = True, symbols: bool = False) -> tuple[list, list]:
        """(names, units) of a list of {name, unit} mappings (or plain names); `symbols`: the names
        appear in expressions (coordinates), else they are labels (inputs, multipliers)."""
        items = self.spec.get(entry)
        if items is None and not required:
            return [], []
        if not isinstance(items, list) or not items:
            self.fail(entry, f"must be a non-empty list of {{name: ..., unit: ...}}, got {items!r}")
        names, units = [], []
        for i, item in enumerate(items):
            if isinstance(item, str):
                item = {"name": item}
            if not isinstance(item, Mapping) or set(item) - {"name", "unit", "description"}:
                self.fail(f"{entry}[{i}]", f"must be a mapping with name, unit (and description), got {item!r}")
            label = item.get("name")
            why = check_name(label) if symbols else (
                None if isinstance(label, str) and label.strip() else f"{label!r} is not a name")
            if why:
                self.fail(f"{entry}[{i}].name", why)
            names.append(item["name"])
            units.append(str(item.get("unit", "")))
        return names, units

    def parameters(self) -> dict:
        """{name: {"value", "nominal", "unit"}}: value is the true one, nominal what the controller believes."""
        raw = self.spec.get("parameters") or {}
        if not isinstance(raw, Mapping):
            self.fail("parameters", f"must be a mapping name -> {{value, nominal, unit}}, got {raw!r}")
        out = {}
        for name, body in raw.items():
            why = check_name(name)
            if why:
                self.fail(f"parameters.{name}", why)
            if not isinstance(body, Mapping):
                body = {"value": body}
            unknown = set(body) - {"value", "nominal", "unit", "description"}
            if unknown:
                self.fail(f"parameters.{name}", f"unknown key(s) {sorted(unknown)} (known: value, nominal, unit, "
                                                 "description)")
            entry = {"unit": str(body.get("unit", ""))}
            for key in ("value", "nominal"):
                v = body.get(key, body.get("value") if key == "nominal" else None)
                if v is None:
                    self.fail(f"parameters.{name}.value", "has no value (give value: NUMBER, the true value)")
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                    self.fail(f"parameters.{name}.{key}", f"must be a finite number, got {v!r}")
                entry[key] = float(v)
            out[name] = entry
        return out

    def expression(self, entry: str, text, symbols, q_only: bool, velocities=()) -> sp.Expr:
        try:
            expr = parse_equation(text, symbols) if entry.startswith("constraints") else \
                parse_expression(text, symbols)
        except ExpressionError as exc:
            self.fail(entry, str(exc))
        if q_only and expr.free_symbols & set(velocities):
            self.fail(entry, f"must be a function of q only, but uses velocities: {text!r}")
        return expr

    def vector(self, entry: str, length: int, symbols, q_only: bool, velocities=()) -> sp.Matrix:
        raw = self.spec.get(entry)
        if not isinstance(raw, list) or len(raw) != length:
            self.fail(entry, f"must be a list of {length} expressions, got {raw!r}")
        return sp.Matrix([self.expression(f"{entry}[{i}]", v, symbols, q_only, velocities)
                          for i, v in enumerate(raw)])

    def matrix(self, entry: str, rows: int, cols: int, symbols, q_only: bool, velocities=(), raw=None,
               what: str = "") -> sp.Matrix:
        raw = self.spec.get(entry) if raw is None else raw
        if not isinstance(raw, list) or len(raw) != rows:
            got = len(raw) if isinstance(raw, list) else repr(raw)
            self.fail(entry, f"must have {rows} rows{what}, got {got}")
        out = []
        for i, row in enumerate(raw):
            if not isinstance(row, list) or len(row) != cols:
                got = len(row) if isinstance(row, list) else repr(row)
                self.fail(f"{entry}[{i}]", f"must have {cols} columns, got {got}")
            out.append([self.expression(f"{entry}[{i}][{j}]", v, symbols, q_only, velocities)
                        for j, v in enumerate(row)])
        return sp.Matrix(out)


def _simp(expr: sp.Expr) -> sp.Expr:
    return sp.simplify(expr) if expr.free_symbols else expr


@dataclass
class _Context:
    """What every derivation step needs: the reader, the symbols of q, q' and the parameters."""

    rd: _Reader
    q_names: list
    q: list
    qd: list
    symbols: dict
    p_true: dict
    rng: np.random.Generator

    @property
    def n(self) -> int:
        return len(self.q)

    def show(self, expr: sp.Expr) -> str:
        """expr for a message, in the file's own names (v, theta_dot), not the internal symbols (p3, qd2)."""
        return str(_simp(expr).xreplace({s: sp.Symbol(name) for name, s in self.symbols.items()}))

    def is_zero(self, expr: sp.Expr) -> bool:
        """Zero symbolically, or (when simplify cannot tell) at 20 random points to 1e-10."""
        if expr == 0 or _simp(expr) == 0:
            return True
        free = sorted(expr.free_symbols, key=str)
        f = sp.lambdify(free, expr, "math")
        for _ in range(20):
            values = [self.p_true[s] if s in self.p_true else self.rng.uniform(-2.0, 2.0) for s in free]
            try:
                v = f(*values)
            except (ValueError, ZeroDivisionError, OverflowError):
                continue
            if not abs(v) <= 1e-10 * (1.0 + max([abs(x) for x in values] + [0.0])):
                return False
        return True


def _dynamics(cx: _Context) -> tuple:
    """(M, V, G) of eq. (1): from T and U (Christoffel form of V), or given."""
    rd, n, q, qd, symbols = cx.rd, cx.n, cx.q, cx.qd, cx.symbols
    energy = "kinetic_energy" in rd.spec or "potential_energy" in rd.spec
    explicit = [key for key in ("mass_matrix", "velocity_matrix", "gravity") if key in rd.spec]
    if energy and explicit:
        rd.fail(explicit[0], "give either kinetic_energy/potential_energy or mass_matrix/velocity_matrix/gravity")
    if energy:
        if "kinetic_energy" not in rd.spec:
            rd.fail("kinetic_energy", "is missing (potential_energy alone does not define M)")
        T = rd.expression("kinetic_energy", rd.spec["kinetic_energy"], symbols, False)
        M = sp.Matrix(n, n, lambda i, j: sp.diff(T, qd[i], qd[j]))
        if M.free_symbols & set(qd):
            rd.fail("kinetic_energy", "is not quadratic in the velocities (M = d^2T/dq'^2 depends on q')")
        quad = (sp.Matrix(qd).T * M * sp.Matrix(qd))[0] / 2
        if not cx.is_zero(sp.expand(T - quad)):
            rd.fail("kinetic_energy", "has terms linear in or free of the velocities: T must be q'^T M(q) q' / 2")
        U = rd.expression("potential_energy", rd.spec.get("potential_energy", 0), symbols, True, qd)
        V = sp.zeros(n, n)
        for k in range(n):
            for j in range(n):
                V[k, j] = sum(sp.Rational(1, 2) * (sp.diff(M[k, j], q[i]) + sp.diff(M[k, i], q[j])
                                                   - sp.diff(M[i, j], q[k])) * qd[i] for i in range(n))
        G = sp.Matrix([sp.diff(U, qi) for qi in q])
    else:
        if "mass_matrix" not in rd.spec:
            rd.fail("mass_matrix", "is missing: give kinetic_energy (and potential_energy) or mass_matrix")
        M = rd.matrix("mass_matrix", n, n, symbols, True, qd, what=" (one per coordinate)")
        for i in range(n):
            for j in range(i + 1, n):
                if not cx.is_zero(M[i, j] - M[j, i]):
                    rd.fail(f"mass_matrix[{i}][{j}]", f"M is not symmetric: M[{i}][{j}] = {M[i, j]} but "
                                                      f"M[{j}][{i}] = {M[j, i]}")
        V = rd.matrix("velocity_matrix", n, n, symbols, False) if "velocity_matrix" in rd.spec else sp.zeros(n, n)
        G = rd.vector("gravity", n, symbols, True, qd) if "gravity" in rd.spec else sp.zeros(n, 1)
    if _simp(M.det()) == 0:
        rd.fail("kinetic_energy/mass_matrix", "M is singular for every q (a coordinate carries no inertia)")
    return M, V, G


def _constraints(cx: _Context) -> tuple:
    """(J^T, A) of eq. (2) from constraint equations c(q, q') = 0 that must be affine in q'."""
    rd, n, qd = cx.rd, cx.n, cx.qd
    raw = rd.spec.get("constraints")
    if not isinstance(raw, list) or not raw:
        rd.fail("constraints", f"must be a non-empty list of equations affine in the velocities, got {raw!r}")
    m = len(raw)
    if m >= n:
        rd.fail("constraints", f"{m} constraints on {n} coordinates leave no motion (need m < n)")
    JT, A = sp.zeros(m, n), sp.zeros(m, 1)
    at_rest = {v: 0 for v in qd}
    for i, text in enumerate(raw):
        entry = f"constraints[{i}]"
        c = rd.expression(entry, text, cx.symbols, False)
        if not c.free_symbols & set(qd):
            rd.fail(entry, f"does not involve any velocity: {text!r} (a constraint reads J(q)^T q' = A(q))")
        for a in range(n):
            for b in range(a, n):
                if not cx.is_zero(sp.diff(c, qd[a], qd[b])):
                    rd.fail(entry, f"is not affine in the velocities (d^2/d{cx.q_names[a]}_dot "
                                   f"d{cx.q_names[b]}_dot is not zero): {text!r}")
        for j in range(n):
            JT[i, j] = _simp(sp.diff(c, qd[j]).subs(at_rest))
        A[i] = _simp(-c.subs(at_rest))
    if _simp((JT * JT.T).det()) == 0:
        rd.fail("constraints", f"J^T has rank {JT.rank(simplify=True)} < m = {m} everywhere: the constraints are "
                               "dependent")
    return JT, A


def _null_space(cx: _Context, JT: sp.Matrix, A: sp.Matrix) -> tuple:
    """(S, eta or None, default z names) from the z entry: S given, from chosen coordinates, or a basis."""
    rd, n, q_names = cx.rd, cx.n, cx.q_names
    m, k = JT.rows, n - JT.rows
    z_spec = rd.spec.get("z")
    if not isinstance(z_spec, Mapping):
        rd.fail("z", "must be a mapping with one of S, coordinates, null_space (and names, units)")
    unknown = set(z_spec) - {"S", "coordinates", "null_space", "names", "units"}
    if unknown:
        rd.fail(f"z.{sorted(unknown)[0]}", "unknown key (known: S, coordinates, null_space, names, units)")
    choice = [key for key in ("S", "coordinates", "null_space") if z_spec.get(key) not in (None, False)]
    if len(choice) != 1:
        rd.fail("z", f"give exactly one of S, coordinates, null_space, got {choice or 'none'}")
    if choice == ["S"]:
        S = rd.matrix("z.S", n, k, cx.symbols, True, cx.qd, raw=z_spec["S"], what=" (one per coordinate)")
        JS = JT * S
        for i in range(m):
            for j in range(k):
                if not cx.is_zero(JS[i, j]):
                    rd.fail("z.S", f"J^T S is not zero (row {i}, column {j}: {cx.show(JS[i, j])}): the columns of S "
                                   "do not lie in the null space of J^T")
        return S, None, [f"z{i + 1}" for i in range(k)]
    if choice == ["null_space"]:
        basis = JT.nullspace(simplify=True)
        if len(basis) != k:
            rd.fail("z.null_space", f"J^T has a null space of dimension {len(basis)}, expected n - m = {k}")
        return sp.Matrix.hstack(*basis).applyfunc(_simp), None, [f"z{i + 1}" for i in range(k)]
    chosen = z_spec["coordinates"]
    if not isinstance(chosen, list) or len(chosen) != k or len(set(map(str, chosen))) != k \
            or not all(c in q_names for c in chosen):
        rd.fail("z.coordinates", f"must be {k} distinct coordinate names (of {q_names}), got {chosen!r}")
    ci = [q_names.index(c) for c in chosen]
    di = [j for j in range(n) if j not in ci]
    JTd, JTc = JT[:, di], JT[:, ci]
    if _simp(JTd.det()) == 0:
        rd.fail("z.coordinates", f"the velocities of {[q_names[j] for j in di]} cannot be solved from the "
                                 "constraints (their columns of J^T are singular): this z does not span the "
                                 "null space of J^T")
    JTd_inv = JTd.inv()
    S, eta = sp.zeros(n, k), sp.zeros(n, 1)       # J^T_d q'_d = A - J^T_c q'_c
    S_d, eta_d = -JTd_inv * JTc, JTd_inv * A
    for col, j in enumerate(ci):
        S[j, col] = 1
    for row, j in enumerate(di):
        eta[j] = _simp(eta_d[row])
        for col in range(k):
            S[j, col] = _simp(S_d[row, col])
    return S, eta, list(chosen)


def _particular(cx: _Context, JT: sp.Matrix, A: sp.Matrix, eta) -> sp.Matrix:
    """eta with J^T eta = A: given in the file, from the coordinate choice, or the minimum-norm one."""
    rd = cx.rd
    if "eta" in rd.spec:
        eta = rd.vector("eta", cx.n, cx.symbols, True, cx.qd)
        res = JT * eta - A
        for i in range(JT.rows):
            if not cx.is_zero(res[i]):
                rd.fail("eta", f"J^T eta - A is not zero (constraint {i}: {cx.show(res[i])})")
        return eta
    if eta is not None:
        return eta
    JtJ = (JT * JT.T).applyfunc(_simp)
    return (JT.T * JtJ.inv() * A).applyfunc(_simp)                 # J (J^T J)^-1 A


def _z_from_q(S: sp.Matrix, eta: sp.Matrix) -> dict:
    """{i: j} where z_i = q_j: row j of S is the unit vector e_i and eta_j = 0 (e.g. the heading)."""
    out = {}
    for j in range(S.rows):
        row = [_simp(S[j, c]) for c in range(S.cols)]
        ones = [c for c in range(S.cols) if row[c] == 1]
        if len(ones) == 1 and all(row[c] == 0 for c in range(S.cols) if c != ones[0]) and _simp(eta[j]) == 0:
            out.setdefault(ones[0], j)
    return out


def _generated_functions(cx: _Context, M, V, G, JT, A, B, S, eta) -> dict:
    """Each generated function: (its arguments and their symbols, its outputs as nested lists)."""
    n, q, qd = cx.n, cx.q, cx.qd
    k, r = S.cols, B.cols
    S_dot, eta_dot = sp.zeros(n, k), sp.zeros(n, 1)
    for j in range(n):                                                  # d/dt along q'
        S_dot += sp.diff(S, q[j]) * qd[j]
        eta_dot += sp.diff(eta, q[j]) * qd[j]
    J, St = JT.T, S.T
    StS = (St * S).applyfunc(_simp)
    if _simp(StS.det()) == 0:
        cx.rd.fail("z", f"S has rank {S.rank(simplify=True)} < n - m = {k} everywhere: its columns are dependent, "
                        "so this z does not span the null space of J^T")
    S1 = (StS.inv() * St).applyfunc(_simp)                              # S1 S = I
    M1 = (St * M * S).applyfunc(_simp)                                  # (8) projected with S^T
    V1 = St * (M * S_dot + V * S)
    G1 = St * (M * eta_dot + V * eta + G)
    B1 = (St * B).applyfunc(_simp)
    zd = [sp.Symbol(f"zd{i}", real=True) for i in range(k)]
    zdd = [sp.Symbol(f"zdd{i}", real=True) for i in range(k)]
    u = [sp.Symbol(f"u{i}", real=True) for i in range(r)]
    kin = S * sp.Matrix(zd) + eta                                        # (7)
    on_kin = dict(zip(qd, kin))
    z_ddot = M1.inv() * (B1 * sp.Matrix(u) - V1.subs(on_kin) * sp.Matrix(zd) - G1.subs(on_kin))
    q_ddot = S * sp.Matrix(zdd) + S_dot.subs(on_kin) * sp.Matrix(zd) + eta_dot.subs(on_kin)
    JtJ = (JT * J).applyfunc(_simp)
    lam = JtJ.inv() * JT * (M * q_ddot + V.subs(on_kin) * kin + G - B * sp.Matrix(u))   # (1), least squares
    residual = JT * sp.Matrix(qd) - A                                    # (2)

    def rows(mat: sp.Matrix) -> list:
        return [[mat[i, j] for j in range(mat.cols)] for i in range(mat.rows)]

    def col(mat: sp.Matrix) -> list:
        return [mat[i] for i in range(mat.rows)]

    Q, QD, ZD, ZDD, U = ("q", q), ("q_dot", qd), ("z_dot", zd), ("z_ddot", zdd), ("tau", u)
    return {
        "M": ([Q], rows(M)), "V": ([Q, QD], rows(V)), "G": ([Q], col(G)), "J": ([Q], rows(J)), "A": ([Q], col(A)),
        "B": ([Q], rows(B)), "S": ([Q], rows(S)), "eta": ([Q], col(eta)), "S_dot": ([Q, QD], rows(S_dot)),
        "eta_dot": ([Q, QD], col(eta_dot)), "S1": ([Q], rows(S1)),
        "kinematics": ([Q, ZD], col(kin)),
        "reduced_terms": ([Q, QD], (rows(M1), rows(V1), col(G1), rows(B1))),
        "reduced_rhs": ([Q, ZD, U], (col(kin), col(z_ddot))),
        "multiplier": ([Q, ZD, ZDD, U], col(lam)),
        "constraint_residual": ([Q, QD], col(residual)),
    }


def derive(spec: Any, path: str) -> dict:
    """Check the file's entries and derive every quantity; return {"meta": ..., "functions": ...}.

    `functions` maps each generated function to (argument names and symbols, outputs)."""
    rd = _Reader(spec, path)
    q_names, q_units = rd.named_list("coordinates", symbols=True)
    n = len(q_names)
    params = rd.parameters()
    dup = {name for name in q_names if q_names.count(name) > 1} | (set(q_names) & set(params))
    if dup:
        rd.fail("coordinates", f"name(s) {sorted(dup)} given twice (coordinates and parameters share one namespace)")
    q = [sp.Symbol(f"q{i}", real=True) for i in range(n)]
    qd = [sp.Symbol(f"qd{i}", real=True) for i in range(n)]
    p_syms = {name: sp.Symbol(f"p{j}", real=True) for j, name in enumerate(params)}
    symbols = {**{name: q[i] for i, name in enumerate(q_names)},
               **{f"{name}_dot": qd[i] for i, name in enumerate(q_names)}, **p_syms}
    cx = _Context(rd, q_names, q, qd, symbols, {p_syms[name]: body["value"] for name, body in params.items()},
                  np.random.default_rng(1))
    M, V, G = _dynamics(cx)
    JT, A = _constraints(cx)
    m, k = JT.rows, n - JT.rows
    input_names, input_units = rd.named_list("inputs")
    if len(input_names) != k:
        rd.fail("inputs", f"the controller inverts S^T B, which needs r = n - m = {k} inputs, got {len(input_names)}")
    B = rd.matrix("input_matrix", n, k, symbols, True, qd, what=" (one per coordinate)")
    mult_names, mult_units = rd.named_list("multipliers", required=False)
    if not mult_names:
        mult_names, mult_units = [f"lambda{i + 1}" for i in range(m)], ["" for _ in range(m)]
    if len(mult_names) != m:
        rd.fail("multipliers", f"must have {m} items (one per constraint), got {len(mult_names)}")
    S, eta, z_default_names = _null_space(cx, JT, A)
    eta = _particular(cx, JT, A, eta)
    z_spec = rd.spec["z"]
    z_names = z_spec.get("names") or z_default_names
    if not isinstance(z_names, list) or len(z_names) != k or not all(isinstance(zn, str) and zn for zn in z_names):
        rd.fail("z.names", f"must be {k} names, got {z_names!r}")
    z_units = z_spec.get("units") or [q_units[q_names.index(zn)] if zn in q_names else "" for zn in z_names]
    if not isinstance(z_units, list) or len(z_units) != k:
        rd.fail("z.units", f"must be {k} units, got {z_units!r}")
    functions = _generated_functions(cx, M, V, G, JT, A, B, S, eta)
    meta = {
        "name": str(rd.spec.get("name") or "system"), "description": str(rd.spec.get("description") or ""),
        "n": n, "m": m, "r": k, "coordinate_names": q_names, "coordinate_units": q_units,
        "z_names": [str(zn) for zn in z_names], "z_units": [str(zu) for zu in z_units],
        "input_names": input_names, "input_units": input_units, "multiplier_names": mult_names,
        "multiplier_units": mult_units, "parameters": params,
        "z_from_q": {str(i): j for i, j in _z_from_q(S, eta).items()}, "pose": _pose(rd, q_names),
        "parameter_symbols": {name: str(sym) for name, sym in p_syms.items()},
    }
    return {"meta": meta, "functions": functions}


def _pose(rd: _Reader, q_names: list) -> dict | None:
    """The coordinates of the planar pose {x, y, heading} (the pose entry, else coordinates named x, y
    and theta/psi/yaw/phi); None when there are none (no PoseStamped/Odometry then)."""
    raw = rd.spec.get("pose")
    if raw is None:
        if "x" not in q_names or "y" not in q_names:
            return None
        return {"x": "x", "y": "y", "heading": next((h for h in HEADING_NAMES if h in q_names), None)}
    if not isinstance(raw, dict) or set(raw) - {"x", "y", "heading"} or not {"x", "y"} <= set(raw):
        rd.fail("pose", f"must be {{x: COORDINATE, y: COORDINATE, heading: COORDINATE (optional)}}, got {raw!r}")
    for key, name in raw.items():
        if name not in q_names:
            rd.fail(f"pose.{key}", f"must name a coordinate (of {q_names}), got {name!r}")
    return {"x": raw["x"], "y": raw["y"], "heading": raw.get("heading")}


# ---- code generation ---------------------------------------------------------------------------
class _Printer(PythonCodePrinter):
    """sympy's Python printer with bare function names (sin, not math.sin): the module is compiled
    against a namespace of math functions for floats or numpy functions for arrays."""

    def __init__(self):
        super().__init__({"fully_qualified_modules": False, "standard": "python3"})


_REWRITE = {sp.sec: lambda a: 1 / sp.cos(a), sp.csc: lambda a: 1 / sp.sin(a), sp.cot: lambda a: sp.cos(a) / sp.sin(a)}


def _leaves(out) -> list:
    if isinstance(out, (list, tuple)):
        return [leaf for item in out for leaf in _leaves(item)]
    return [out]


def _rebuild(out, it, fmt):
    if isinstance(out, tuple):
        return "(" + ", ".join(_rebuild(item, it, fmt) for item in out) + ")"
    if isinstance(out, list):
        return "[" + ", ".join(_rebuild(item, it, fmt) for item in out) + "]"
    return fmt(next(it))


def generate_source(derivation: dict, batch: bool, path: str = "") -> str:
    """The Python text of every function (def NAME(args..., p): ...), for floats or (batch) arrays."""
    printer = _Printer()
    p_keys = {sym: name for name, sym in derivation["meta"]["parameter_symbols"].items()}
    out_lines = []
    for name, (args, outputs) in derivation["functions"].items():
        leaves = [sp.sympify(leaf) for leaf in _leaves(outputs)]
        for func, rewrite in _REWRITE.items():
            leaves = [leaf.replace(func, rewrite) for leaf in leaves]
        replacements, reduced = sp.cse(leaves, symbols=sp.numbered_symbols("x"), order="none")
        used = set()
        for _, e in replacements:
            used |= {str(s) for s in e.free_symbols}
        for e in reduced:
            used |= {str(s) for s in e.free_symbols}
        lines = [f"def {name}({', '.join(a for a, _ in args)}, p):"]
        for arg, syms in args:
            lines.append(f"    {', '.join(str(s) for s in syms)}{',' if len(syms) == 1 else ''} = {arg}")
        for sym in sorted(used & set(p_keys), key=lambda s: int(s[1:])):
            lines.append(f"    {sym} = p[{p_keys[sym]!r}]")
        for sym, e in replacements:
            lines.append(f"    {sym} = {printer.doprint(e)}")
        if batch:
            lines.append(f"    _zero = 0.0 * {args[0][1][0]}")
        fmt = (lambda e: f"{printer.doprint(e)} + _zero") if batch else printer.doprint
        lines.append(f"    return {_rebuild(outputs, iter(reduced), fmt)}")
        text = "\n".join(lines)
        if "Not supported" in text or "#" in text:
            raise SystemFileError(path, name, "the derived expression uses a function the code generator cannot "
                                              "print as plain Python")
        out_lines.append(text)
    return "\n\n\n".join(out_lines) + "\n"
