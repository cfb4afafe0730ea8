"""vehicle_emulator.sh rejects bad noise, latency, rates, seed, MAVLink ids and --vehicle-set keys, naming the flag."""
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("flag, value", [("--noise-position", "-1"), ("--noise-yaw", "inf"), ("--latency", "nan")])
def test_bad_noise_or_latency_is_rejected_naming_the_flag(flag, value):
    result = subprocess.run(["bash", str(REPO / "scripts" / "vehicle_emulator.sh"), flag, value, "--duration", "1"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode != 0
    assert flag in result.stderr and "Traceback" not in result.stderr


@pytest.mark.parametrize("flag, value", [("--duration", "nan"), ("--telemetry-rate", "-5"), ("--physics-rate", "inf"),
                                         ("--command-timeout", "0")])
def test_bad_rates_and_durations_exit_2_naming_the_flag(flag, value):
    """--duration nan used to run forever, --telemetry-rate -5 exited 1."""
    args = [flag, value] + ([] if flag == "--duration" else ["--duration", "1"])
    result = subprocess.run(["bash", str(REPO / "scripts" / "vehicle_emulator.sh"), "--url", "udpout:127.0.0.1:14999",
                             *args], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    assert f"{flag} must be a finite number" in result.stderr and "Traceback" not in result.stderr


def _emulator(*args: str) -> subprocess.CompletedProcess:
    """The emulator sending to a port nobody listens on, for half a second at most."""
    return subprocess.run(["bash", str(REPO / "scripts" / "vehicle_emulator.sh"), "--url", "udpout:127.0.0.1:14699",
                           "--duration", "0.5", *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("flag, value, message", [
    ("--seed", "-1", "--seed must be an integer >= 0, got -1"),
    ("--system-id", "256", "--system-id must be 1..255 (0 is MAVLink's broadcast id), got 256"),
    ("--system-id", "0", "--system-id must be 1..255 (0 is MAVLink's broadcast id), got 0"),
    ("--component-id", "-1", "--component-id must be 1..255 (0 is MAVLink's broadcast id), got -1"),
    ("--physics-rate", "75", "--physics-rate must be a multiple of --telemetry-rate (50 Hz), got 75"),
    ("--physics-rate", "25", "--physics-rate must be a multiple of --telemetry-rate (50 Hz), got 25")])
def test_bad_seed_ids_and_physics_rate_exit_2_with_one_line(flag, value, message):
    """These ended in a traceback and exit 1 (seed, ids), or 75 Hz silently ran at 100 Hz (trial 8 U-14, U-15)."""
    result = _emulator(flag, value)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().splitlines() == [f"vehicle_emulator.sh: {message}"]


@pytest.mark.parametrize("pair, hint", [("half_beam=0.4", "did you mean vehicle.half_beam?"), ("bogus=1", "")])
def test_undotted_vehicle_set_key_is_refused_like_a_dotted_misspelling(pair, hint):
    """An undotted --vehicle-set key was silently ignored while vehicle.half_bem was refused (trial 8 U-15)."""
    result = _emulator("--vehicle-set", pair)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"vehicle_emulator: {pair.split('=')[0]}: unknown vehicle parameter")
    assert hint in lines[0] and "known: " in lines[0] and "half_beam" in lines[0]


def test_a_multiple_of_the_telemetry_rate_still_runs():
    """The accepted side of the checks: 100 Hz physics over 50 Hz telemetry, seed 0, ids 255, runs and says so."""
    result = _emulator("--physics-rate", "100", "--seed", "0", "--system-id", "255", "--component-id", "255")
    assert result.returncode == 0, result.stderr
    assert "physics 100 Hz" in result.stdout and "Traceback" not in result.stderr
