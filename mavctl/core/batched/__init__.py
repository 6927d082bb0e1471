"""The paper's hierarchy over N vehicles at once, in numpy (arrays with a leading N axis).

Each module is the batched twin of the scalar block of the same name in mavctl.core:
position_controller (54), allocator1 (55)-(58), attitude_controller (32) with (46),
allocator2 (62)-(65) and controller (the two-rate FlightController). The scalar blocks stay
the reference the service flies; tests/test_batched.py holds these to them (1e-12 on the
same inputs). Each vehicle may have its own airframe parameters (same geometry class: same
nr and effectiveness structure) and its own gains (stack.py).

Every operation is written in the scalar code's order (same sums, same products, same
libm calls) so that a batch reproduces the scalar runs bit for bit wherever numpy's
elementwise arithmetic equals CPython's.
"""
