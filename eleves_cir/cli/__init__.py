"""Stage 8, the command line: :mod:`.main` (the ``elevesc`` commands; the console script is
``eleves_cir.cli.main:main``), :mod:`.destination` (checks of an output path before a run)."""
