"""`python -m experiments COMMAND`: the command line of experiments/cli.py (Ctrl-C or SIGTERM: one
line; a reader that stops early, `| head`: quietly)."""

from runs import command_line

from .cli import main

if __name__ == "__main__":
    command_line(main)
