"""``python -m rgbaz``: the ``rgbaz`` command (for environments without the console script on PATH)."""
from rgbaz.cli.main import main

if __name__ == "__main__":
    main()
