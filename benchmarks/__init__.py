"""benchmarks: scripts that measure speed and quality (``python -m benchmarks.<name>``)."""
