"""Chapter 5: the error dynamics of the closed loop, its linearisation and mean-square error."""
