"""Figures (PNG bytes; nothing is written here): the four-panel run figure
(:mod:`.run`), the sweep histograms (:mod:`.sweep`) and the comparison's convergence and
tracking plots (:mod:`.comparison`). Drawn on a :class:`matplotlib.figure.Figure` with the
Agg canvas: no pyplot state and no backend switch, so a caller's matplotlib set-up is left
alone. Inputs are simulation results and plain arrays, never the studies' objects."""
