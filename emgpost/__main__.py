"""``python -m emgpost``: the command line."""

from emgpost.app.cli import console

console()
