"""Train the safe debris-capture policy: the full two-task curriculum (`python train.py --help`; the code is
mjx_debris/train_cli.py, also installed as the mjx-debris-train command)."""

from mjx_debris.train_cli import entry

if __name__ == "__main__":
    entry()
