"""Sub-commands of ``surgkb``, one module per area (see ``surgkb.cli``)."""
