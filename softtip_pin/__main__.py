"""``python -m softtip_pin`` runs the ``softtip`` command."""

from .cli import main

raise SystemExit(main())
