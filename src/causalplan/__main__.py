"""``python -m causalplan``: the same entry point as the ``causalplan`` command."""

from causalplan.cli.entry import main

if __name__ == "__main__":
    main()
