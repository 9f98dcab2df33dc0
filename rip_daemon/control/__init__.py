"""The control law and its design: the controller interface, observer + LQR, reference schedule."""
