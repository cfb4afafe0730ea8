"""recorder_node counts what a publisher sent while DDS discovery had dropped the recorder (issue 10 trial 3,
item 67): a process stopped past its lease is dropped by the publisher, which then writes to no reader and
raises no message-lost event; "0 lost" was reported. The publisher's sequence numbers show the gap.
The recorder gets a 2 s lease (test/helpers.py short_lease_profile), so it need not be stopped for the default 20 s.
"""
from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pytest
from helpers import short_lease_profile
from bag_helpers import bag_sh, metadata, published_count, start_recorder

pytestmark = pytest.mark.ros
PHASED = Path(__file__).with_name("phased_publisher.py")


def test_messages_sent_while_the_recorder_was_dropped_are_counted_lost(ros_process, tmp_path, monkeypatch):
    profile = short_lease_profile(tmp_path)
    monkeypatch.setenv("FASTDDS_DEFAULT_PROFILES_FILE", str(profile))   # the recorder's only
    bag = tmp_path / "dropped"
    rec = start_recorder(ros_process, bag)
    monkeypatch.delenv("FASTDDS_DEFAULT_PROFILES_FILE")
    pub = ros_process.python(PHASED, "/affine_nh/state", "300", "200", "300")
    pub.wait_for_output("^phase1$", timeout=60)
    rec._signal(signal.SIGSTOP)
    try:
        pub.wait_for_output("^phase2$", timeout=60)
    finally:
        rec._signal(signal.SIGCONT)
    assert published_count(pub, "/affine_nh/state", timeout=60) == 800
    time.sleep(1.0)     # the last reliable samples
    assert rec.stop() == 0, rec.output()
    custom = metadata(bag)["custom_data"]
    written = json.loads(custom["affine_nh.written"])["/affine_nh/state"]
    lost = json.loads(custom["affine_nh.lost"])["/affine_nh/state"]
    assert (written, lost) == (600, 200), rec.output()
    assert "lost 200" in bag_sh("info", bag).stdout
