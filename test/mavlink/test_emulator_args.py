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
