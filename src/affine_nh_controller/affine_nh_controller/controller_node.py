"""controller_node: not implemented yet (work in progress, see the open issues)."""


def main(args=None) -> None:
    raise SystemExit("controller_node is not implemented yet")
