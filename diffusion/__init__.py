"""Empty until its issue lands (see the issues list)."""
