"""`python -m uvmodel`: the same command line as the `uvmodel` console script."""

from uvmodel.cli import main

if __name__ == "__main__":
    main()
