"""Running the controller: the session that assembles a run, the fixed-rate loop, its clocks."""
