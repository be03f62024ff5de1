"""The per-object fan-out: which merged IDs are objects, and their sampled, masked views."""
