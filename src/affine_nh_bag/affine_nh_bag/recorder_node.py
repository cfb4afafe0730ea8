"""recorder_node: not implemented yet (work in progress, see the open issues)."""


def main(args=None) -> None:
    raise SystemExit("recorder_node is not implemented yet")
