"""Input files of the offline CLIs (issue 10, trial 3): one check for every file a user names (a FIFO
never hangs), one YAML loader (a key given twice is an error), an empty configuration is refused,
and values quoted in messages are abbreviated. Real scripts, the user's environment (no
ROS_DOMAIN_ID), stderr read, nothing left behind."""
import os
from pathlib import Path

import pytest

from helpers import run_script

REPO = Path(__file__).resolve().parents[2]
SLED_FILE = REPO / "config" / "systems" / "sled_on_conveyor.yaml"


def _script(tmp_path, name, *args, timeout=60):
    return run_script(tmp_path, name, *args, timeout=timeout)


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "fifo.yaml"
    os.mkfifo(path)
    return path


@pytest.mark.parametrize("name, args", [
    ("study.sh", ("robustness", "--vessel", "{fifo}")),                   # trial 3 item 35: hung
    ("study.sh", ("robustness", "--config", "{fifo}")),                   # item 37: hung
    ("simulate.sh", ("--config", "{fifo}")),
    ("simulate.sh", ("--set", "plant.system=file:{fifo}")),               # a system file
    ("analyze.sh", ("{fifo}",)),                                          # a bag that is a FIFO
    ("bag.sh", ("info", "{fifo}")),
])
def test_a_fifo_is_refused_at_once_not_read(tmp_path, fifo, name, args):
    code, err = _script(tmp_path, name, *[a.format(fifo=fifo) for a in args], "--out" if name != "bag.sh" else "--json",
                        *([str(tmp_path / "out")] if name != "bag.sh" else []), timeout=30)
    assert code == 2, err
    assert f"is not a regular file: {fifo}" in err, err
    assert len(err.strip().splitlines()) == 1, err


def test_study_a_directory_or_oversized_vessel_file_is_bad_input(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_text("vehicle: {}\n" + "#" * (2 << 20) + "\n")
    for path, text in ((tmp_path, f"--vessel: is a directory: {tmp_path}"), (big, "bytes, more than the")):
        code, err = _script(tmp_path, "study.sh", "robustness", "--vessel", str(path), "--out", str(tmp_path / "o"))
        assert code == 2 and text in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


def test_empty_config_is_refused(tmp_path):
    """Trial 3 item 1: an empty --config ran the defaults without a word (chosen: refused, exit 2)."""
    empty = tmp_path / "empty.yaml"
    empty.write_text("# nothing but a comment\n")
    code, err = _script(tmp_path, "simulate.sh", "--config", str(empty), "--duration", "1", "--out", str(tmp_path / "o"))
    assert code == 2, err
    assert f"{empty} is empty (no keys)" in err and "leave --config out to run the defaults" in err, err
    assert not (tmp_path / "o" / "summary.json").exists()


def test_a_key_given_twice_names_the_key_and_both_lines(tmp_path):
    """Trial 3 item 4: `controller: {ks: 2.0, ks: 3.0}` silently ran ks = 3."""
    dup = tmp_path / "dup.yaml"
    dup.write_text("controller:\n  ks: 2.0\n  gamma: 8\n  ks: 3.0\n")
    code, err = _script(tmp_path, "simulate.sh", "--config", str(dup), "--duration", "1", "--out", str(tmp_path / "o"))
    assert code == 2, err
    assert "controller.ks is given twice (lines 2 and 4)" in err and len(err.strip().splitlines()) == 1, err
    flow = tmp_path / "flow.yaml"
    flow.write_text("controller: {ks: 2.0, ks: 3.0}\n")
    code, err = _script(tmp_path, "study.sh", "robustness", "--config", str(flow), "--out", str(tmp_path / "s"))
    assert code == 2 and "controller.ks is given twice (lines 1 and 1)" in err, err


def test_the_one_loader_rejects_duplicates_in_vessel_and_system_files(tmp_path):
    from affine_nh_core.errors import ConfigError
    from affine_nh_core.system_file import load_system
    from affine_nh_core.vessel import load_vessel_config
    vessel = tmp_path / "vessel.yaml"
    vessel.write_text("vehicle:\n  mass: 2\n  mass: 3\n")
    with pytest.raises(ConfigError, match=r"vehicle\.mass is given twice \(lines 2 and 3\)"):
        load_vessel_config(str(vessel))
    system = tmp_path / "sled.yaml"
    system.write_text(SLED_FILE.read_text() + "name: again\n")
    with pytest.raises(ConfigError, match=r"name is given twice"):
        load_system(f"file:{system}", use_cache=False)


def test_a_huge_wrong_length_value_is_abbreviated_in_the_message(tmp_path):
    """Trial 3 item 5: 1e6 values of plant.q0 echoed 5 MB into the one stderr line."""
    big = tmp_path / "q0.yaml"
    big.write_text("plant:\n  q0: [" + ", ".join(["0.0"] * 20000) + "]\n")
    code, err = _script(tmp_path, "simulate.sh", "--config", str(big), "--out", str(tmp_path / "o"))
    assert code == 2, err
    assert "plant.q0: must have 3 components for boat_on_river, got 20000" in err and "(20000 values)" in err, err
    assert len(err) < 400, len(err)


def test_system_file_residual_is_in_the_file_names(tmp_path):
    """Trial 3 item 8: `J^T eta - A is not zero (constraint 0: -p3*sin(q2))`: internal symbols."""
    from affine_nh_core.errors import SystemFileError
    from affine_nh_core.system_file import load_system
    text = SLED_FILE.read_text()
    assert "eta: [v, 0, 0]" in text
    path = tmp_path / "sled_eta.yaml"
    path.write_text(text.replace("eta: [v, 0, 0]", "eta: [0, 0, 0]"))
    with pytest.raises(SystemFileError, match=r"J\^T eta - A is not zero \(constraint 0: -v\*sin\(theta\)\)"):
        load_system(f"file:{path}", use_cache=False)


def test_analyze_labels_must_match_the_bags(tmp_path):
    """Trial 3 item 39: three labels for two bags: the extra label was dropped without a word."""
    code, err = _script(tmp_path, "simulate.sh", "--duration", "1", "--out", str(tmp_path / "run"), "--quiet", "--bag")
    assert code == 0, err
    bag = str(tmp_path / "run" / "bag")
    for labels, text in (("a,b,c", "--labels: 3 labels for 2 bags"), ("a", "--labels: 1 labels for 2 bags")):
        code, err = _script(tmp_path, "analyze.sh", bag, bag, "--labels", labels, "--out", str(tmp_path / "an"))
        assert code == 2 and text in err and len(err.strip().splitlines()) == 1, err
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    for args, text in ((("--config", str(fifo)), f"analyze.sh: error: --config: is not a regular file: {fifo}"),
                       (("--scenario", "moon"), "analyze.sh: error: --scenario: unknown scenario 'moon'")):
        code, err = _script(tmp_path, "analyze.sh", bag, *args, "--out", str(tmp_path / "an"), timeout=30)
        assert code == 2 and err.startswith(text) and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "an").exists()       # refused before any directory is made


def test_metadata_of_another_run_is_refused_and_repair_rewrites_it(tmp_path):
    """Trial 3 item 30: a metadata.yaml of another run beside a .mcap: info and analyze showed its counts."""
    import shutil
    for duration, name in (("1", "a"), ("2", "b")):
        code, err = _script(tmp_path, "simulate.sh", "--duration", duration, "--out", str(tmp_path / name),
                            "--quiet", "--bag")
        assert code == 0, err
    bag = tmp_path / "a" / "bag"
    shutil.copy(tmp_path / "b" / "bag" / "metadata.yaml", bag / "metadata.yaml")
    text = (f"{bag}/metadata.yaml: does not describe bag_0.mcap (8000 messages listed, the .mcap holds 4000; "
            f"another run's, or the file was replaced while it was being recorded?); `scripts/bag.sh repair {bag}` rewrites it")
    for args in (("bag.sh", "info", str(bag)), ("analyze.sh", str(bag), "--out", str(tmp_path / "an"))):
        code, err = _script(tmp_path, *args)
        assert code == 2 and text in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "an").exists()
    code, err = _script(tmp_path, "bag.sh", "repair", str(bag))
    assert code == 0, err
    code, err = _script(tmp_path, "bag.sh", "info", str(bag), "--json")
    assert code == 0, err
