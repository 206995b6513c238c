"""``python -m vpa`` runs the ``vpa`` command."""

from vpa.cli import entry

entry()
