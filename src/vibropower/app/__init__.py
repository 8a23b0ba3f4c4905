"""Layer 9, app: the command line (:mod:`.cli`) and the figures (:mod:`.plotting`)."""
