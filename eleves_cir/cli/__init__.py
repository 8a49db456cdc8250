"""Stage 8, the command line: :mod:`.main` (the ``elevesc`` commands), :mod:`.destination`
(checks of an output path before a run)."""


def main() -> None:  # pragma: no cover - the console script's entry point lives in .main
    from .main import main as _main
    _main()
