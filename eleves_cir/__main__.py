"""``python -m eleves_cir``: the ``elevesc`` command."""

from .cli.main import main

main()
