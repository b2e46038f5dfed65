"""``python -m forcevision`` trains (see forcevision.train)."""

from forcevision.train import main

if __name__ == "__main__":
    main()
