"""The ``flexid`` command (console script and ``python -m flexid``).

Stop signals are handled from here on (:func:`flexid.interrupts.handle_stops_early`), before
typer and the CLI are imported; :func:`flexid.cli.main` then takes over.
"""

import sys

from flexid import interrupts


def main() -> None:
    interrupts.handle_stops_early()
    try:
        from flexid.cli import main as cli_main

        cli_main()  # handles stops itself once its first lines have installed its handler
    except KeyboardInterrupt:  # a stop while the CLI was imported, or before its handler was in place
        sys.stderr.write(f"interrupted: {interrupts.BEFORE_START}\n")
        raise SystemExit(130) from None


if __name__ == "__main__":
    main()
