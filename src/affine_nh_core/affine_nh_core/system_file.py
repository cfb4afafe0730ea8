"""A mechanical system from its equations: a system file (YAML, docs/systems.md) as a ConstrainedModel.

`load_system(path)` returns a SystemDefinition (names, parameters, compiled functions); its
`model(nominal=False)` is a GeneratedModel with the true (plant) or nominal (controller) parameter
values.  The symbolic derivation (affine_nh_core.symbolic, sympy) runs once per file content: the
generated Python text is cached under the cache directory (AFFINE_NH_CACHE_DIR, else
$XDG_CACHE_HOME/affine_nh, else ~/.cache/affine_nh), keyed by the SHA-256 of the file and of the
generator's own source, so a second load does not import sympy.

Why compiling the cached text is safe: it is text we generated from a parsed, whitelisted
expression tree (expressions.py); an entry is used only if its recorded hashes match the file and
the generator, its text hashes to the recorded value, and its syntax tree contains nothing but
function definitions, assignments, arithmetic, calls of the math/numpy functions of GENERATED_CALLS
and subscripts p['name'].  It runs with no builtins.  Anything else (a corrupt, truncated or edited
entry) is ignored and rebuilt.
"""
from __future__ import annotations

import ast
import functools
import hashlib
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
import numpy as np

from .errors import ConfigError, InvalidInputError, SystemFileError, format_vector
from .model import ConstrainedModel

PREFIX = "file:"
CACHE_FORMAT = "affine_nh_system_cache/1"
FUNCTION_NAMES = ("M", "V", "G", "J", "A", "B", "S", "eta", "S_dot", "eta_dot", "S1", "kinematics",
                  "reduced_terms", "reduced_rhs", "multiplier", "constraint_residual")
_MATH = {"sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin, "acos": math.acos,
         "atan": math.atan, "atan2": math.atan2, "sinh": math.sinh, "cosh": math.cosh, "tanh": math.tanh,
         "exp": math.exp, "log": math.log, "sqrt": math.sqrt, "abs": abs, "pi": math.pi, "e": math.e}
_NUMPY = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos, "atan": np.arctan,
          "atan2": np.arctan2, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp, "log": np.log,
          "sqrt": np.sqrt, "abs": np.abs, "pi": np.pi, "e": np.e}
#: The only names generated code may call.
GENERATED_CALLS = frozenset(k for k, v in _MATH.items() if callable(v))


def is_system_file(system: str) -> bool:
    """True for a plant.system value naming a system file ('file:PATH')."""
    return isinstance(system, str) and system.startswith(PREFIX)


def repository_root() -> Path | None:
    """The checkout this package runs from ($AFFINE_NH_ROOT, or the parent holding config/ and src/)."""
    if os.environ.get("AFFINE_NH_ROOT"):
        return Path(os.environ["AFFINE_NH_ROOT"])
    return checkout_root()


def checkout_root() -> Path | None:
    """The parent of this package's source holding config/paper.yaml and src/ (None when installed elsewhere)."""
    for parent in Path(__file__).resolve().parents:
        if (parent / "config" / "paper.yaml").is_file() and (parent / "src").is_dir():
            return parent
    return None


def resolve_path(system: str) -> Path:
    """The file of 'file:PATH': absolute as given; relative to the current directory, else to the
    repository root (so 'file:config/systems/boat_on_river.yaml' works from anywhere in a checkout)."""
    text = system[len(PREFIX):] if is_system_file(system) else system
    path = Path(text).expanduser()
    if not text.strip():
        raise SystemFileError(system, "plant.system", "names no file (write file:path/to/system.yaml)")
    if path.is_absolute() or path.is_file():
        return path
    root = repository_root()
    if root is not None and (root / path).is_file():
        return root / path
    return path


def cache_dir() -> Path:
    """AFFINE_NH_CACHE_DIR, else $XDG_CACHE_HOME/affine_nh, else ~/.cache/affine_nh (per user)."""
    if os.environ.get("AFFINE_NH_CACHE_DIR"):
        return Path(os.environ["AFFINE_NH_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "affine_nh"


@functools.cache
def generator_version() -> str:
    """SHA-256 of the generator's sources: a changed derivation or printer invalidates the cache."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for name in ("expressions.py", "symbolic.py", "system_file.py"):
        digest.update((here / name).read_bytes())
    return digest.hexdigest()[:16]


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# ---- the cache ---------------------------------------------------------------------------------
def _check_generated(source: str) -> None:
    """Raise ValueError unless `source` has the shape of our generated text (see the module docstring)."""
    tree = ast.parse(source, mode="exec")
    allowed = (ast.Module, ast.FunctionDef, ast.arguments, ast.arg, ast.Assign, ast.Return, ast.Name, ast.Load,
               ast.Store, ast.Tuple, ast.List, ast.BinOp, ast.UnaryOp, ast.Add, ast.Sub, ast.Mult, ast.Div,
               ast.Pow, ast.USub, ast.UAdd, ast.Constant, ast.Call, ast.Subscript)
    defined = []
    for node in ast.walk(tree):
        if not isinstance(node, allowed):
            raise ValueError(f"{type(node).__name__} in generated code")
        if isinstance(node, ast.Name) and node.id.startswith("_") and node.id != "_zero":
            raise ValueError(f"name {node.id}")
        if isinstance(node, ast.Call) and (not isinstance(node.func, ast.Name) or node.func.id not in GENERATED_CALLS
                                           or node.keywords):
            raise ValueError("call of a function outside the whitelist")
        if isinstance(node, ast.Subscript) and not (isinstance(node.value, ast.Name) and node.value.id == "p"
                                                    and isinstance(node.slice, ast.Constant)
                                                    and isinstance(node.slice.value, str)):
            raise ValueError("subscript other than p['name']")
        if isinstance(node, ast.Constant) and not isinstance(node.value, (int, float, str)):
            raise ValueError("constant")
        if isinstance(node, ast.FunctionDef):
            if node.decorator_list or node.returns or node.args.defaults or node.args.kw_defaults:
                raise ValueError("decorated function or default arguments")
            defined.append(node.name)
    if any(not isinstance(s, ast.FunctionDef) for s in tree.body) or tuple(defined) != FUNCTION_NAMES:
        raise ValueError("unexpected top-level statements")


def _compile(source: str, namespace: dict) -> dict:
    _check_generated(source)
    scope = {"__builtins__": {}, **namespace}
    exec(compile(source, "<affine_nh generated model>", "exec"), scope)  # noqa: S102 - checked text, see above
    return {name: scope[name] for name in FUNCTION_NAMES}


def _compile_record(record: dict):
    """(scalar, batch) functions of a cache record, or None if its text does not compile and define them."""
    try:
        return _compile(record["source_scalar"], _MATH), _compile(record["source_batch"], _NUMPY)
    except Exception:  # noqa: BLE001 - any failure means the entry is not ours: rebuild it
        return None


def _read_cache(entry_path: Path, file_hash: str, version: str) -> dict | None:
    """The cache record if it is intact and ours for this file and generator, else None."""
    try:
        record = json.loads(entry_path.read_text())
        if not (isinstance(record, dict) and record.get("format") == CACHE_FORMAT
                and record.get("file_sha256") == file_hash and record.get("generator") == version):
            return None
        sources = record["source_scalar"], record["source_batch"]
        if _sha256("\0".join(sources).encode()) != record["source_sha256"]:
            return None
        for source in sources:
            _check_generated(source)
        if not isinstance(record.get("meta"), dict):
            return None
        return record
    except (OSError, ValueError, KeyError, TypeError, SyntaxError, RecursionError):
        return None


def _write_cache(entry_path: Path, record: dict) -> None:
    """Write atomically (temporary file + rename in the same directory); a failure only costs speed."""
    try:
        entry_path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        fd, tmp = tempfile.mkstemp(prefix=entry_path.name + ".", suffix=".tmp", dir=entry_path.parent)
        with os.fdopen(fd, "w") as f:
            json.dump(record, f)
        os.replace(tmp, entry_path)
    except OSError:
        try:
            os.unlink(tmp)  # type: ignore[possibly-undefined]
        except (OSError, NameError):
            pass


# ---- loading -----------------------------------------------------------------------------------
@dataclass
class LoadInfo:
    """How a definition was obtained: from the cache, or derived (then the sympy time)."""

    cache_hit: bool
    cache_path: Path
    derive_seconds: float = 0.0


class SystemDefinition:
    """A loaded system file: metadata (names, units, parameters) and the compiled functions."""

    def __init__(self, path: Path, meta: dict, scalar: dict, batch: dict, info: LoadInfo):
        self.path, self.meta, self.scalar, self.batch, self.info = path, meta, scalar, batch, info
        self.n, self.m, self.r = int(meta["n"]), int(meta["m"]), int(meta["r"])

    def parameter_values(self, nominal: bool = False) -> dict:
        key = "nominal" if nominal else "value"
        return {name: body[key] for name, body in self.meta["parameters"].items()}

    def model(self, nominal: bool = False) -> "GeneratedModel":
        return GeneratedModel(self, self.parameter_values(nominal), nominal)


_LOADED: dict = {}


def load_system(system, use_cache: bool = True) -> SystemDefinition:
    """Load 'file:PATH' (or a path): from the in-process table, the cache, or by deriving it."""
    path = resolve_path(str(system))
    from .inputs import read_input_bytes, reason
    try:
        data = read_input_bytes(path, "plant.system")
    except ConfigError as exc:
        raise SystemFileError(path, "plant.system", f"cannot read the system file: {reason(exc)}") from None
    file_hash = _sha256(data)
    version = generator_version()
    key = (file_hash, version)
    if use_cache and key in _LOADED:
        meta, scalar, batch, info = _LOADED[key]
        return SystemDefinition(path, meta, scalar, batch, info)
    entry_path = cache_dir() / "systems" / f"{file_hash[:32]}-{version}.json"
    record = _read_cache(entry_path, file_hash, version) if use_cache else None
    compiled = _compile_record(record) if record is not None else None
    info = LoadInfo(compiled is not None, entry_path)
    if compiled is None:
        record, info.derive_seconds = _derive(path, data, file_hash, version)
        compiled = _compile(record["source_scalar"], _MATH), _compile(record["source_batch"], _NUMPY)
        _write_cache(entry_path, record)
    scalar, batch = compiled
    _LOADED[key] = (record["meta"], scalar, batch, info)
    return SystemDefinition(path, record["meta"], scalar, batch, info)


def _derive(path: Path, data: bytes, file_hash: str, version: str):
    import time
    from .config import yaml_load
    import yaml
    t0 = time.perf_counter()
    try:
        spec = yaml_load(data.decode("utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise SystemFileError(path, "<file>", f"is not valid YAML: {exc}") from None
    try:
        from . import symbolic
    except ImportError as exc:  # pragma: no cover - sympy is pinned in scripts/requirements.txt
        raise SystemFileError(path, "<file>", f"deriving a system file needs sympy: {exc}") from None
    try:
        derivation = symbolic.derive(spec, str(path))
        sources = (symbolic.generate_source(derivation, False, str(path)),
                   symbolic.generate_source(derivation, True, str(path)))
    except SystemFileError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever sympy raises on an odd expression is bad input
        raise SystemFileError(path, "<derivation>", f"sympy could not derive the model: {type(exc).__name__}: "
                                                    f"{exc}") from None
    record = {"format": CACHE_FORMAT, "file_sha256": file_hash, "generator": version,
              "meta": derivation["meta"], "source_scalar": sources[0], "source_batch": sources[1],
              "source_sha256": _sha256("\0".join(sources).encode())}
    return record, time.perf_counter() - t0


# ---- the model ---------------------------------------------------------------------------------
class GeneratedModel(ConstrainedModel):
    """ConstrainedModel whose matrices and closed forms are the generated functions of a system file."""

    def __init__(self, definition: SystemDefinition, parameters: dict, nominal: bool = False):
        meta = definition.meta
        self.definition = definition
        self.n, self.m, self.r = definition.n, definition.m, definition.r
        self.name = meta["name"]
        self.coordinate_names = tuple(meta["coordinate_names"])
        self.z_names = tuple(meta["z_names"])
        self.input_names = tuple(meta["input_names"])
        self.multiplier_names = tuple(meta["multiplier_names"])
        self.z_from_q = {int(i): int(j) for i, j in meta["z_from_q"].items()}
        pose = meta.get("pose")
        self.pose_coordinates = (pose["x"], pose["y"], pose["heading"]) if pose else None
        self.nominal = nominal
        self._p = dict(parameters)
        f, fb = definition.scalar, definition.batch
        self._f, self._fb = f, fb
        # the hot paths: bound once (no dict look-up per call)
        self._kin, self._terms, self._rhs = f["kinematics"], f["reduced_terms"], f["reduced_rhs"]
        self._mult, self._res = f["multiplier"], f["constraint_residual"]

    def params(self) -> dict:
        return dict(self._p)

    def _matrix(self, name: str, *args) -> np.ndarray:
        return np.array(self._f[name](*[np.asarray(a, float).tolist() for a in args], self._p), dtype=float)

    def M(self, q): return self._matrix("M", q)
    def V(self, q, q_dot): return self._matrix("V", q, q_dot)
    def G(self, q): return self._matrix("G", q)
    def J(self, q): return self._matrix("J", q)
    def A(self, q): return self._matrix("A", q)
    def B(self, q): return self._matrix("B", q)
    def S(self, q): return self._matrix("S", q)
    def eta(self, q): return self._matrix("eta", q)
    def S_dot(self, q, q_dot): return self._matrix("S_dot", q, q_dot)
    def eta_dot(self, q, q_dot): return self._matrix("eta_dot", q, q_dot)
    def S1(self, q): return self._matrix("S1", q)

    # The closed forms: floats (xp=math) or arrays over runs (xp=numpy, where a domain error gives NaN
    # and the batch stops the run).  A domain error of a float evaluation (sqrt(-1), log(0), 1/0 at a
    # singular q) is an InvalidInputError naming the function and q, not a bare math error.
    def kinematics(self, q, z_dot, xp=math, p=None):
        if xp is not math:
            return self._fb["kinematics"](q, z_dot, p or self._p)
        try:
            return self._kin(q, z_dot, p or self._p)
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            raise self._domain_error("kinematics", q, exc) from None

    def reduced_terms(self, q, q_dot, xp=math, p=None):
        if xp is not math:
            return self._fb["reduced_terms"](q, q_dot, p or self._p)
        try:
            return self._terms(q, q_dot, p or self._p)
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            raise self._domain_error("reduced_terms", q, exc) from None

    def reduced_rhs(self, q, z_dot, tau, xp=math, p=None):
        if xp is not math:
            return self._fb["reduced_rhs"](q, z_dot, tau, p or self._p)
        try:
            return self._rhs(q, z_dot, tau, p or self._p)
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            raise self._domain_error("reduced_rhs", q, exc) from None

    def multiplier(self, q, z_dot, z_ddot, tau, xp=math, p=None):
        if xp is not math:
            return self._fb["multiplier"](q, z_dot, z_ddot, tau, p or self._p)
        try:
            return self._mult(q, z_dot, z_ddot, tau, p or self._p)
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            raise self._domain_error("multiplier", q, exc) from None

    def constraint_residual(self, q, q_dot, xp=math, p=None):
        if xp is not math:
            return self._fb["constraint_residual"](q, q_dot, p or self._p)
        try:
            return self._res(q, q_dot, p or self._p)
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            raise self._domain_error("constraint_residual", q, exc) from None

    def _domain_error(self, function: str, q, exc: Exception) -> InvalidInputError:
        return InvalidInputError(f"{self.name} ({self.definition.path.name}): {function} cannot be evaluated at "
                                 f"q={format_vector(q)}: {exc}")

    def describe(self) -> str:
        values = ", ".join(f"{k}={v:g}" for k, v in self._p.items())
        return f"{self.name} from {self.definition.path.name} ({'nominal' if self.nominal else 'true'}: {values})"


# ---- checks at the initial state ---------------------------------------------------------------
def check_initial_state(definition: SystemDefinition, q0, where: str = "plant.q0",
                        condition_max: float = 1e8) -> None:
    """Raise SystemFileError naming the file and the entry when, at q0 (with true or nominal values),
    M is not symmetric positive definite, J^T has rank < m, S does not span the null space of J^T,
    or S^T B is singular."""
    path = definition.path
    q0 = [float(v) for v in q0]
    for nominal in (False, True):
        model = definition.model(nominal)
        which = "nominal" if nominal else "true"
        try:
            M, J, S, B = model.M(q0), model.J(q0), model.S(q0), model.B(q0)
            mats = {"M": M, "J": J, "S": S, "B": B, "eta": model.eta(q0), "A": model.A(q0)}
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            raise SystemFileError(path, "<model>", f"cannot be evaluated at {where}={q0} ({which} parameters): "
                                                   f"{exc}") from None
        for name, value in mats.items():
            if not np.all(np.isfinite(value)):
                raise SystemFileError(path, _ENTRY[name], f"is not finite at {where}={q0} ({which} parameters)")
        try:
            _check_matrices(path, where, q0, which, definition, M, J, S, B, condition_max)
        except np.linalg.LinAlgError as exc:  # finite but huge entries (a parameter of 1e308): no factorisation
            raise SystemFileError(path, "parameters", f"the model cannot be checked numerically at {where}={q0} "
                                                      f"({which} parameters): {exc}; its largest entry is "
                                                      f"{max(float(np.max(np.abs(v))) for v in mats.values()):.3g} "
                                                      "(rescale the units)") from None


def _check_matrices(path, where: str, q0: list, which: str, definition: SystemDefinition, M, J, S, B,
                    condition_max: float) -> None:
    """The rank and definiteness checks of check_initial_state at one q0 (numpy may raise LinAlgError)."""
    eig = np.linalg.eigvalsh(0.5 * M + 0.5 * M.T)   # not 0.5 * (M + M.T): that overflows for entries near 1e308
    if np.max(np.abs(M - M.T)) > 1e-9 * (1.0 + np.max(np.abs(M))) or not eig[0] > 0.0:
        raise SystemFileError(path, _ENTRY["M"], f"M is not symmetric positive definite at {where}={q0} "
                                                 f"({which} parameters): eigenvalues {np.round(eig, 6).tolist()}")
    m, k = definition.m, definition.n - definition.m
    rank_J = np.linalg.matrix_rank(J)
    if rank_J < m:
        raise SystemFileError(path, "constraints", f"J^T has rank {rank_J} < m = {m} at {where}={q0}: the "
                                                   "constraints are dependent there")
    rank_S = np.linalg.matrix_rank(S)
    if rank_S < k or np.max(np.abs(J.T @ S)) > 1e-9 * (1.0 + np.max(np.abs(S))):
        raise SystemFileError(path, "z", f"S has rank {rank_S} < n - m = {k} at {where}={q0}: this choice of z "
                                         "does not span the null space of J^T there")
    StB = S.T @ B
    cond = np.linalg.cond(StB)
    if not cond <= condition_max:
        raise SystemFileError(path, "input_matrix", f"S^T B is singular at {where}={q0} (condition number "
                                                    f"{cond:.3g}): the inputs cannot steer z there")


_ENTRY = {"M": "kinetic_energy/mass_matrix", "J": "constraints", "A": "constraints", "S": "z", "eta": "eta",
          "B": "input_matrix"}
