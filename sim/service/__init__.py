"""The simulated vehicle process, `mavctl sim`: the plant behind the vehicle link (MAVLink)."""
