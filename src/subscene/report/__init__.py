"""Per-cloud records, the paper's tables and figures."""
