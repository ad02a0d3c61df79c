"""Measure a saved policy (`python eval.py --help`; the code is mjx_debris/eval_cli.py, also installed as the
mjx-debris-eval command)."""

from mjx_debris.eval_cli import entry

if __name__ == "__main__":
    entry()
