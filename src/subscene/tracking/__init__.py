"""detect → **track → merge** and the views that judge them (Gantt, tracking metrics)."""
