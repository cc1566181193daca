"""The paper's experiments: metrics, tables, plots and videos."""
