"""Generated model folders (output of `itogen generate`; never edit by hand)."""
