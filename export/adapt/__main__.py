"""``python -m dmn_export.adapt``: dmn-adapt, as dmn-eval --adapt-minutes runs it."""
from dmn_export.adapt.cli import adapt_command

adapt_command()
