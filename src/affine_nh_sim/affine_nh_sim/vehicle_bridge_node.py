"""vehicle_bridge: not implemented yet (work in progress, see the open issues)."""


def main(args=None) -> None:
    raise SystemExit("vehicle_bridge is not implemented yet")
