"""Tables and figures (matplotlib, Agg backend: no display needed)."""
