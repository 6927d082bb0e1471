"""mavctl: FNTSMC flight control for multirotors with an even number (>= 4) of fixed rotors.

Silva Jr & Santos, "Fast Nonsingular Terminal Sliding Mode Flight Control for Multirotor
Aerial Vehicles". One module per block of the paper's Fig. 2: position_controller (PC),
allocator1 (CA1), attitude_controller (AC), allocator2 (CA2), composed by controller.
"""

__version__ = "0.1.0"
