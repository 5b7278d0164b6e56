"""dyngen's benchmark suite: ``python -m benchmarks`` or ``dyngen bench`` (see README.md)."""
