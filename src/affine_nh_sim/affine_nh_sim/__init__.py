"""Plant node and the bridges that can stand in its place (MAVLink vehicle bridge)."""
