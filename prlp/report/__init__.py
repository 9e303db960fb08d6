"""Reports: data summaries and plots (matplotlib, Agg backend, imported lazily)."""
