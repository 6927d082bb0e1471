"""The PX4-like face towards the ground station: commander (modes, arming, commands,
failsafes, streams), navigator, mission and parameter protocols, PX4 modes."""
