"""Safety: the states, the fault kinds and the supervisor that alone decides them."""
