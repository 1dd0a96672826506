"""``python -m nerftwin`` (and ``torchrun -m nerftwin``): the same as the ``nerftwin`` command."""

from nerftwin.cli import main

if __name__ == "__main__":
    main()
