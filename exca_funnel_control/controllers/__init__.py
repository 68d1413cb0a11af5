"""Joint-space controllers: backstepping funnel variants C1/C2/C3 and the PID baseline."""
