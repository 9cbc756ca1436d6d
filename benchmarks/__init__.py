"""benchmarks: scripts that measure speed and closed-loop quality (``python -m benchmarks.<name>``)."""
