"""Sub-command groups of the ``prlp`` CLI, one module each (cheap to import)."""
