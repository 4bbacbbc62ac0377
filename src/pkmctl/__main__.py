"""``python -m pkmctl``: the ``pkmctl`` command, for when its script is not on the PATH."""

from pkmctl.entry import main

__all__: list[str] = []

if __name__ == "__main__":
    main()
