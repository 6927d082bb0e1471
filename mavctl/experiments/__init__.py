"""Experiments on top of mavctl and sim: the paper's scenarios, fault scenarios, HIL in
process and over MAVLink, the demo flight and plots. The only layer that uses both."""
