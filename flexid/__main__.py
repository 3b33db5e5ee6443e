"""The ``flexid`` command (console script and ``python -m flexid``).

Stop signals are handled from here on (:data:`flexid.interrupts.STOP`), before typer and the CLI
are imported; a stop during those imports exits 130 with one ``interrupted:`` line.
"""

import sys

from flexid import interrupts


def main() -> None:
    interrupts.STOP.install()
    try:
        from flexid.cli import main as cli_main
    except KeyboardInterrupt:  # a stop while the CLI was imported
        sys.stderr.write(f"interrupted: {interrupts.BEFORE_START}\n")
        raise SystemExit(130) from None
    cli_main()


if __name__ == "__main__":
    main()
