"""A populated message of every affine_nh_msgs type survives a DDS round trip between two processes."""

from __future__ import annotations

import json
from pathlib import Path

from msg_samples import STATUS_CONSTANTS, differences, msg_class, populated_set, to_plain

PEER = Path(__file__).resolve().parent / "roundtrip_peer.py"


def test_every_message_type_round_trips_between_two_processes(ros_process, ros_domain, tmp_path):
    out = tmp_path / "received.json"
    sub = ros_process.python(PEER, "sub", str(out), "45")
    sub.wait_for_output(r"^READY", timeout=30)
    pub = ros_process.python(PEER, "pub")
    pub.wait_for_output(r"^PUBLISHING", timeout=30)

    assert sub.wait(timeout=60) == 0, sub.describe() + "\n" + pub.describe()
    assert pub.running, f"the publisher died while publishing:\n{pub.describe()}"
    assert pub.pid != sub.pid
    assert pub.stop() == 0, pub.describe()

    received = json.loads(out.read_text(encoding="utf-8"))
    expected = {key: to_plain(msg) for key, msg in populated_set().items()}
    assert set(received) == set(expected)
    problems = []
    for key, fields in expected.items():
        problems += [f"{key}.{d}" for d in differences(fields, received[key])]
    assert not problems, "fields changed on the way:\n" + "\n".join(problems)

    # The status code of each ControllerStatus arrived as the named constant it was sent as.
    cls = msg_class("ControllerStatus")
    codes = {const: received[f"ControllerStatus.{const}"]["status"] for const in STATUS_CONSTANTS}
    assert codes == {const: getattr(cls, const) for const in STATUS_CONSTANTS}
    assert len(set(codes.values())) == len(STATUS_CONSTANTS)
