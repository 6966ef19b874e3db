"""Experimental parts of signal_marl: useful for research, outside the stable API (they may change or
go without notice).

- `signal_marl.experimental.planning`: the clairvoyant rollout planner, a reference bound that
  knows the future (``--controller clairvoyant``).
"""
