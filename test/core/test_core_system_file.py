"""System files (affine_nh_core.system_file, symbolic, expressions): the boat and the wheeled robot
reproduced from their equations, the cache, the safe parser, and every rejection of bad input."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from affine_nh_core import system_file
from affine_nh_offline import cli
from affine_nh_core.boat import BoatOnRiver
from affine_nh_core.closed_loop import run_closed_loop, summarize
from affine_nh_core.config import build_model, build_nominal_model, load_config
from affine_nh_core.errors import SystemFileError
from affine_nh_core.model import check_model
from affine_nh_core.system_file import load_system
from affine_nh_core.wheeled_robot import WheeledMobileRobot

REPO = Path(__file__).resolve().parents[2]
SYSTEMS = REPO / "config" / "systems"
BOAT_FILE = SYSTEMS / "boat_on_river.yaml"
ROBOT_FILE = SYSTEMS / "wheeled_robot.yaml"


@pytest.fixture(autouse=True)
def private_cache(tmp_path_factory, monkeypatch):
    """Each test module run derives into its own cache directory (never the user's)."""
    monkeypatch.setenv("AFFINE_NH_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "system_cache"))


MATRICES_Q = ("M", "G", "J", "A", "B", "S", "eta")
MATRICES_Q_QDOT = ("V", "S_dot", "eta_dot")


@pytest.mark.parametrize("path, builtin", [(BOAT_FILE, BoatOnRiver()), (ROBOT_FILE, WheeledMobileRobot())])
def test_file_reproduces_the_hand_written_model(path, builtin):
    generated = load_system(path).model()
    assert (generated.n, generated.m, generated.r) == (builtin.n, builtin.m, builtin.r)
    assert generated.z_from_q == builtin.z_from_q and generated.z_names == builtin.z_names
    rng = np.random.default_rng(7)
    worst = {}
    for _ in range(100):
        q, q_dot = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
        for name in MATRICES_Q:
            err = np.max(np.abs(getattr(generated, name)(q) - getattr(builtin, name)(q)))
            worst[name] = max(worst.get(name, 0.0), err)
        for name in MATRICES_Q_QDOT:
            err = np.max(np.abs(getattr(generated, name)(q, q_dot) - getattr(builtin, name)(q, q_dot)))
            worst[name] = max(worst.get(name, 0.0), err)
    assert max(worst.values()) <= 1e-12, worst
    assert check_model(generated, [0.3, -0.4, 0.7]).ok


def test_paper_run_from_the_file_gives_the_builtin_summary():
    builtin = load_config(REPO / "config" / "paper.yaml")
    from_file = load_config(REPO / "config" / "paper.yaml", {"plant.system": f"file:{BOAT_FILE}"})
    assert build_model(from_file).name == "boat_on_river" and build_nominal_model(from_file).params() == {
        "mass": 1.0, "inertia": 1.0, "c": 1.0}
    a, b = summarize(run_closed_loop(builtin), "paper", 0.0), summarize(run_closed_loop(from_file), "paper", 0.0)
    for key, value in a.items():
        np.testing.assert_allclose(b[key], value, rtol=0, atol=1e-9, err_msg=key) if not isinstance(value, str) \
            else None
    assert a["e1_norm_final"] < 1e-3 * a["e1_norm_initial"]


def test_second_load_does_not_import_sympy(tmp_path, monkeypatch):
    monkeypatch.setenv("AFFINE_NH_CACHE_DIR", str(tmp_path))
    system_file._LOADED.clear()
    first = load_system(ROBOT_FILE)
    assert not first.info.cache_hit and first.info.cache_path.is_file() and first.info.derive_seconds > 0
    # a new process with sympy made unimportable: the cached text is compiled, sympy is never needed
    code = ("import sys; sys.modules['sympy'] = None\n"
            "from affine_nh_core.system_file import load_system\n"
            f"d = load_system({str(ROBOT_FILE)!r})\n"
            "print(d.info.cache_hit, d.model().reduced_rhs([0.0, 0.0, 0.3], [1.0, 0.5], [0.2, 0.1]))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert proc.returncode == 0, proc.stderr
    hit, rest = proc.stdout.split(" ", 1)
    assert hit == "True"
    assert rest.strip() == str(first.model().reduced_rhs([0.0, 0.0, 0.3], [1.0, 0.5], [0.2, 0.1]))


def test_corrupt_or_edited_cache_entry_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("AFFINE_NH_CACHE_DIR", str(tmp_path))
    system_file._LOADED.clear()
    entry = load_system(BOAT_FILE).info.cache_path
    good = json.loads(entry.read_text())
    marker = tmp_path / "pwned"
    # truncated JSON, then an entry whose text calls something outside the whitelist (with its
    # source hash recomputed so that only the syntax check can catch it)
    edited = dict(good)
    edited["source_scalar"] = good["source_scalar"].replace(
        "def M(q, p):", f"def M(q, p):\n    open({str(marker)!r}, 'w')", 1)
    edited["source_sha256"] = system_file._sha256("\0".join((edited["source_scalar"],
                                                              edited["source_batch"])).encode())
    defaults = dict(good)     # code that would run at definition time, through a default argument
    defaults["source_scalar"] = good["source_scalar"].replace(
        "def M(q, p):", f"def M(q, p=open({str(marker)!r}, 'w')):", 1)
    defaults["source_sha256"] = system_file._sha256("\0".join((defaults["source_scalar"],
                                                                defaults["source_batch"])).encode())
    for bad_text in (entry.read_text()[:100], json.dumps(edited), json.dumps(defaults)):
        entry.write_text(bad_text)
        system_file._LOADED.clear()
        again = load_system(BOAT_FILE)
        assert not again.info.cache_hit
        again.model().M([0.0, 0.0, 0.0])
        assert not marker.exists()
        assert json.loads(entry.read_text())["source_scalar"] == good["source_scalar"]
    system_file._LOADED.clear()
    assert load_system(BOAT_FILE).info.cache_hit


def _variant(tmp_path, old, new, name="bad.yaml", base=BOAT_FILE):
    text = base.read_text()
    assert old in text, old
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


CONSTRAINT = "cos(theta)*y_dot - sin(theta)*x_dot = c*x*cos(theta)"


@pytest.mark.parametrize("text", [
    "__import__('os').system('touch PWNED')",
    "().__class__.__bases__[0].__subclasses__()",
    "x.real",
    "(lambda: 1)()",
    "eval('1')",
    "sin(theta, key=1)",
    "[y_dot for y_dot in (1,)]",
    "'text'",
    "x ^ 2",
    "2**10**10",
])
def test_expressions_outside_the_whitelist_are_rejected_and_never_run(tmp_path, text, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = _variant(tmp_path, CONSTRAINT, '"' + text + ' = 0"')
    system_file._LOADED.clear()
    with pytest.raises(SystemFileError) as info:
        load_system(path)
    assert str(path) in str(info.value) and "constraints[0]" in str(info.value)
    assert not (tmp_path / "PWNED").exists()


BAD_INPUTS = {
    "malformed expression": (CONSTRAINT, "cos(theta*y_dot = c", "constraints[0]: malformed expression"),
    "unknown symbol": ("kinetic_energy: mass/2", "kinetic_energy: mas/2", "kinetic_energy: unknown symbol 'mas'"),
    "parameter without value": ("c:       {value: 1.0, unit: 1/s,", "c:       {unit: 1/s,",
                                "parameters.c.value: has no value"),
    "wrong dimensions": ("  - [sin(theta), 0]\n  - [0, 1]\nz:", "  - [0, 1]\nz:", "input_matrix: must have 3 rows"),
    "constraint not affine": (CONSTRAINT, "cos(theta)*y_dot**2 - sin(theta)*x_dot = c*x*cos(theta)",
                              "constraints[0]: is not affine in the velocities"),
    "M not positive definite": ("inertia/2 * theta_dot**2", "inertia/2 * theta_dot**2 * (theta - 1)",
                                "kinetic_energy/mass_matrix: M is not symmetric positive definite at plant.q0"),
    "J^T rank < m": (CONSTRAINT, "x*cos(theta)*y_dot - x*sin(theta)*x_dot = c*x**2*cos(theta)",
                     "constraints: J^T has rank 0 < m = 1 at plant.q0"),
    "S^T B singular": ("  - [cos(theta), 0]\n  - [sin(theta), 0]\n  - [0, 1]\nz:",
                       "  - [cos(theta), 0]\n  - [-sin(theta), 0]\n  - [0, 1]\nz:",
                       "input_matrix: S^T B is singular at plant.q0"),
    "S does not span": ("    - [sin(theta), 0]\n    - [cos(theta), 0]\n    - [0, 1]",
                        "    - [sin(theta), sin(theta)]\n    - [cos(theta), cos(theta)]\n    - [0, 0]",
                        "z: S has rank 1 < n - m = 2 everywhere"),
    "S not in the null space": ("    - [sin(theta), 0]\n    - [cos(theta), 0]",
                                "    - [cos(theta), 0]\n    - [sin(theta), 0]",
                                "z.S: J^T S is not zero"),
    "coordinates do not span": ("  S:\n    - [sin(theta), 0]\n    - [cos(theta), 0]\n    - [0, 1]",
                                "  coordinates: [y, x]", "z.coordinates: the velocities of ['theta'] cannot be solved"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_system_file_exits_2_naming_file_and_entry(tmp_path, capsys, case):
    old, new, message = BAD_INPUTS[case]
    path = _variant(tmp_path, old, new)
    system_file._LOADED.clear()
    code = cli.main(["--config", str(REPO / "config" / "paper.yaml"), "--set", f"plant.system=file:{path}",
                     "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and f"{path}: {message}" in err, err


def test_simulate_sh_rejects_a_bad_system_file(tmp_path):
    path = _variant(tmp_path, CONSTRAINT, "\"__import__('os').system('touch PWNED') = 0\"")
    proc = subprocess.run(["bash", str(REPO / "scripts" / "simulate.sh"), "--set", f"plant.system=file:{path}",
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path, env={k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"})
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and f"{path}: constraints[0]: attribute access ('.') is not allowed" in \
        proc.stderr
    assert not (tmp_path / "PWNED").exists()


def test_missing_system_file_is_bad_input():
    with pytest.raises(SystemFileError, match="cannot read the system file"):
        load_config(REPO / "config" / "paper.yaml", {"plant.system": "file:/nonexistent/system.yaml"})


def test_builtin_keys_have_no_effect_with_a_system_file(capsys, tmp_path):
    code = cli.main(["--set", f"plant.system=file:{BOAT_FILE}", "--set", "plant.m0=0.5", "--out", str(tmp_path)])
    assert code == 2 and "plant.m0: has no effect with plant.system=file:" in capsys.readouterr().err


SLED_FILE = SYSTEMS / "sled_on_conveyor.yaml"
SLED_CONFIG = REPO / "config" / "sled_on_conveyor.yaml"


def test_sled_on_conveyor_model_identities():
    model = build_model(load_config(SLED_CONFIG))
    assert (model.n, model.m, model.r, model.z_from_q) == (3, 1, 2, {1: 2})
    rng = np.random.default_rng(3)
    for _ in range(10):
        report = check_model(model, rng.uniform(-2, 2, 3))
        assert report.ok, report.message
    # the belt makes the constraint affine: A = v sin(theta) is not zero
    assert model.A([0.0, 0.0, 0.4])[0] == pytest.approx(0.5 * np.sin(0.4))


@pytest.mark.parametrize("z_choice", ["  null_space: true", "  coordinates: [x, theta]"])
def test_sled_with_derived_S_and_minimum_norm_eta(tmp_path, z_choice):
    """The same sled with S computed (null-space basis, or from chosen coordinates) and eta left to
    the derivation: the identities still hold, and eta is the minimum-norm (or coordinate) solution."""
    text = SLED_FILE.read_text()
    start, end = text.index("  S:\n"), text.index("eta: [v, 0, 0]")
    path = tmp_path / "sled_derived.yaml"
    path.write_text(text[:start] + z_choice + "\n" + text[end:].split("\n", 1)[1])
    model = load_system(path).model()
    q = [0.1, -0.2, 0.4]
    assert check_model(model, q).ok, check_model(model, q).message
    J, A, eta = model.J(q), model.A(q), model.eta(q)
    if "null_space" in z_choice:
        np.testing.assert_allclose(eta, J @ np.linalg.solve(J.T @ J, A), atol=1e-14)
    else:
        assert model.z_from_q == {0: 0, 1: 2} and eta[0] == eta[2] == 0.0


def test_sled_on_conveyor_closed_loop_converges():
    cfg = load_config(SLED_CONFIG)
    ts = run_closed_loop(cfg)
    assert ts.meta["system"] == "sled_on_conveyor" and ts.meta["input_names"] == ["thrust", "yaw_moment"]
    assert ts.e1_norm[-1] < 1e-3 * ts.e1_norm[0]
    assert np.max(np.abs(ts.constraint_residual)) < 1e-9


def test_batch_varies_the_parameters_of_a_system_file(tmp_path):
    from affine_nh_core.batch import run_batch
    cfg = load_config(SLED_CONFIG, {"run.duration": 2.0})
    batch = run_batch(cfg, {"mass": [2.3, 2.6], "v": [0.5, 0.8]})
    variant = _variant(tmp_path, "mass:    {value: 2.3", "mass:    {value: 2.6", "sled_b.yaml", SLED_FILE)
    variant.write_text(variant.read_text().replace("v:       {value: 0.5", "v:       {value: 0.8"))
    singles = [cfg, load_config(SLED_CONFIG, {"run.duration": 2.0, "plant.system": f"file:{variant}"})]
    for run, single in zip(batch, singles):
        expected = summarize(run_closed_loop(single), cfg.scenario, 0.0)
        assert run["error"] is None
        for key in ("e1_norm_final", "theta_hat_final", "tau_max_abs", "e_lambda_max_abs"):
            np.testing.assert_allclose(run[key], expected[key], rtol=1e-9, atol=1e-12, err_msg=key)
        assert run["constraint_residual_max_abs"] < 1e-9
    assert batch[1]["parameters"]["v"] == 0.8
    with pytest.raises(Exception, match="unknown key 'm0'"):
        run_batch(cfg, {"m0": [0.1]})


def test_bag_and_analysis_of_a_system_file_run(tmp_path, monkeypatch, capsys):
    """simulate --bag of the sled, then the bag analysis from another directory: the same summary and
    the paper's figures, labelled with the file's names."""
    analysis = pytest.importorskip("affine_nh_bag.analysis")
    out = tmp_path / "run"
    assert cli.main(["--config", str(SLED_CONFIG), "--duration", "1", "--out", str(out), "--bag", "--quiet"]) == 0
    monkeypatch.chdir(tmp_path)
    result = analysis.analyze([out / "bag"], tmp_path / "analysis", log=lambda *a: None)
    offline = json.loads((out / "summary.json").read_text())
    got = result["summaries"][0]
    assert got["scenario"] == "sled_on_conveyor"
    for key in ("e1_norm_final", "theta_hat_final", "tau_max_abs", "constraint_residual_max_abs"):
        np.testing.assert_allclose(got[key], offline[key], rtol=1e-12, atol=1e-15, err_msg=key)
    for name in ("fig2_e1", "fig5_tau", "trajectory"):
        assert result["paths"][name].is_file()


def test_other_n_and_m_rolling_disk(tmp_path):
    """n = 4, m = 2 (test/systems/rolling_disk_on_conveyor.yaml, z from chosen coordinates): the
    identities, the offline loop, the figures and a batch all take the other sizes."""
    from affine_nh_core.batch import run_batch
    from affine_nh_core.plots import plot_paper_figures, plot_trajectory
    cfg = load_config(REPO / "test" / "systems" / "rolling_disk.yaml")
    model = build_model(cfg)
    assert (model.n, model.m, model.r, model.z_from_q) == (4, 2, 2, {0: 3, 1: 2})
    assert check_model(model, [0.1, 0.2, 0.3, 0.4]).ok
    ts = run_closed_loop(cfg)
    assert ts.q.shape == (cfg.samples, 4) and ts.multiplier.shape == (cfg.samples, 2)
    assert ts.e1_norm[-1] < 1e-3 * ts.e1_norm[0] and np.max(np.abs(ts.constraint_residual)) < 1e-9
    assert all(path.is_file() for path in plot_paper_figures(ts, out_dir=tmp_path))
    assert plot_trajectory(ts, tmp_path / "trajectory.png").is_file()
    short = load_config(REPO / "test" / "systems" / "rolling_disk.yaml", {"run.duration": 1.0})
    run = run_batch(short, {"v": [0.4]})[0]
    expected = summarize(run_closed_loop(short), short.scenario, 0.0)
    np.testing.assert_allclose(run["e1_norm_final"], expected["e1_norm_final"], rtol=1e-9)


def test_three_inputs_offline_and_batch():
    """r = n - m = 3 (test/systems/sled_with_heave.yaml): the controller and the batch solve the 3 x 3
    S^T B; batch run 0 equals the single run, and a varied parameter changes the run."""
    from affine_nh_core.batch import run_batch
    cfg = load_config(REPO / "test" / "systems" / "sled_with_heave_run.yaml", {"run.duration": 2.0})
    model = build_model(cfg)
    assert (model.n, model.m, model.r) == (4, 1, 3) and check_model(model, [0.1, 0.2, 0.3, 0.4]).ok
    single = summarize(run_closed_loop(cfg), cfg.scenario, 0.0)
    batch = run_batch(cfg, {"mh": [0.6, 0.7]})
    assert batch[0]["error"] is None and len(batch[0]["tau_max_abs"]) == 3
    for key in ("e1_norm_final", "theta_hat_final", "tau_max_abs", "constraint_residual_max_abs"):
        np.testing.assert_allclose(batch[0][key], single[key], rtol=1e-9, atol=1e-15, err_msg=key)
    assert batch[1]["e1_norm_final"] != batch[0]["e1_norm_final"]
    assert single["e1_norm_final"] < 0.2 * single["e1_norm_initial"]


def test_pose_coordinates_of_a_system_file(tmp_path):
    """Coordinates not named x, y: the file's pose entry says which are the planar pose (for the
    plant's PoseStamped/Odometry and the trajectory plot); a pose naming no coordinate is rejected."""
    from affine_nh_core.plots import plot_trajectory
    base = REPO / "test" / "systems" / "rolling_disk_on_conveyor.yaml"
    text = base.read_text().replace("{name: x,", "{name: px,").replace("{name: y,", "{name: py,")
    text = text.replace("x_dot", "px_dot").replace("y_dot", "py_dot").replace("sin(alpha)*y", "sin(alpha)*py")
    path = tmp_path / "disk_renamed.yaml"
    path.write_text(text + "pose: {x: px, y: py, heading: theta}\n")
    cfg = load_config(REPO / "test" / "systems" / "rolling_disk.yaml", {"plant.system": f"file:{path}",
                                                                          "run.duration": 0.5})
    model = build_model(cfg)
    assert model.pose_coordinates == ("px", "py", "theta")
    ts = run_closed_loop(cfg)
    assert ts.meta["pose_coordinates"] == ["px", "py", "theta"]
    assert plot_trajectory(ts, tmp_path / "trajectory.png").is_file()
    conversions = pytest.importorskip("affine_nh_ros.conversions")
    assert conversions.planar_pose_indices(model) == (0, 1, 2)
    no_pose = tmp_path / "disk_no_pose.yaml"
    no_pose.write_text(text)
    assert load_system(no_pose).model().pose_coordinates is None
    with pytest.raises(Exception, match=r"have no 'x' and 'y' to publish a pose from \(a system file names them"):
        conversions.planar_pose_indices(load_system(no_pose).model())
    bad = tmp_path / "disk_bad_pose.yaml"
    bad.write_text(text + "pose: {x: px, y: z}\n")
    with pytest.raises(SystemFileError, match=r"pose.y: must name a coordinate"):
        load_system(bad)


def test_domain_error_of_a_generated_function_is_a_clear_error(tmp_path):
    """sqrt of a negative number at some q: an InvalidInputError naming the function and q (the plant
    turns it into SimulationDivergedError, the controller's callers into a stopped run), no math error."""
    from affine_nh_core.errors import InvalidInputError
    path = _variant(tmp_path, "  - [cos(theta), 0]\n  - [sin(theta), 0]\n  - [0, 1]\nz:",
                    "  - [cos(theta)*sqrt(1 - y), 0]\n  - [sin(theta), 0]\n  - [0, 1]\nz:")
    model = load_system(path).model()
    assert np.all(np.isfinite(model.reduced_terms([0.5, 0.0, 0.5], [0.1, 0.2, 0.3])[3]))
    with pytest.raises(InvalidInputError, match=r"boat_on_river \(bad.yaml\): reduced_terms cannot be evaluated "
                                                r"at q=\[2, 0, 0.5\]: math domain error"):
        model.reduced_terms([2.0, 0.0, 0.5], [0.1, 0.2, 0.3])


def test_concurrent_cold_loads_share_one_intact_entry(tmp_path, monkeypatch):
    """Two processes derive the same file at once into an empty cache: all succeed, the entry is
    whole (written to a temporary file and renamed), no temporary file is left, and it is then a hit."""
    code = (f"from affine_nh_core.system_file import load_system\n"
            f"print(load_system({str(ROBOT_FILE)!r}).model().M([0.0, 0.0, 0.1])[0][0])\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "AFFINE_NH_CACHE_DIR": str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for _ in range(2)]
    outputs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), outputs
    assert {out.strip() for out, _ in outputs} == {"11.0"}
    entries = list((tmp_path / "systems").iterdir())
    assert len(entries) == 1 and entries[0].suffix == ".json", entries
    system_file._LOADED.clear()
    monkeypatch.setenv("AFFINE_NH_CACHE_DIR", str(tmp_path))
    assert load_system(ROBOT_FILE).info.cache_hit


def test_explicit_mass_matrix_equals_the_energy_form(tmp_path):
    """M, V, G given instead of T and U: the same model as the energy form (wheeled robot); an
    asymmetric M is rejected naming the entry."""
    energy = "kinetic_energy: mass/2 * (x_dot**2 + y_dot**2) + inertia/2 * theta_dot**2\n"
    explicit = ("mass_matrix: [[mass, 0, 0], [0, mass, 0], [0, 0, inertia]]\n"
                "velocity_matrix: [[0, 0, 0], [0, 0, 0], [0, 0, 0]]\ngravity: [0, 0, 0]\n")
    path = _variant(tmp_path, energy, explicit, "robot_explicit.yaml", ROBOT_FILE)
    a, b = load_system(ROBOT_FILE).model(), load_system(path).model()
    q, q_dot = [0.3, -0.2, 0.9], [0.1, 0.4, -0.3]
    for name in MATRICES_Q:
        np.testing.assert_array_equal(getattr(a, name)(q), getattr(b, name)(q), err_msg=name)
    assert a.reduced_rhs(q, [0.2, 0.1], [1.0, -1.0]) == b.reduced_rhs(q, [0.2, 0.1], [1.0, -1.0])
    bad = _variant(tmp_path, energy, explicit.replace("[[mass, 0, 0]", "[[mass, 0.5, 0]"), "robot_asym.yaml",
                   ROBOT_FILE)
    with pytest.raises(SystemFileError, match=r"mass_matrix\[0\]\[1\]: M is not symmetric"):
        load_system(bad)


def test_a_huge_finite_parameter_is_checked_without_a_numpy_error(tmp_path):
    """A mass of 1e308 is finite, but 0.5 * (M + M.T) overflowed and eigvalsh raised LinAlgError (a traceback
    from simulate.sh and run_sim.sh's pre-check, issue 10 trial): the checks now run at that scale."""
    path = _variant(tmp_path, "mass:    {value: 1.1,", "mass:    {value: 1e308,")
    system_file._LOADED.clear()
    with np.errstate(all="raise"):
        cfg = load_config(REPO / "config" / "paper.yaml", {"plant.system": f"file:{path}"})
    assert cfg.plant.system == f"file:{path}"
