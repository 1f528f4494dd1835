"""`python -m graspeval`: the same command line as the `graspeval` console script."""

from graspeval.cli import main

if __name__ == "__main__":
    main()
