"""``python -m mapfbench.cli``: the mapfbench command line."""

from mapfbench.cli import main

main()
