"""``python -m vio_bench.cli``."""

from vio_bench.cli import main

main()
