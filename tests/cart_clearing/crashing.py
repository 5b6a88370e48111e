"""A controller that dies of a bug at once (``fmrc run --controller tests.cart_clearing.crashing``):
the session must end and show the traceback."""

raise RuntimeError("a policy bug: this controller never plays")
