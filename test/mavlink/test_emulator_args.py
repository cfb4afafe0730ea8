"""vehicle_emulator.sh rejects noise and latency values that are negative or not finite, naming the flag."""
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
