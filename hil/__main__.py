"""`python -m hil`: the same entry point as the `hil` console script."""

from hil.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
