"""`python -m gbtorch.eval CHECKPOINT [...]`: the evaluation CLI (same as the gbtorch-eval console script)."""
import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
