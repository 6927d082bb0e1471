"""The controller process, `mavctl run`: the controller app and its runner (sockets, clock,
scheduling), state checks, rate estimation, rotor-failure detection, loop statistics."""
