"""``python -m softtip_pin`` runs the ``softtip`` command."""

from .cli.main import main

raise SystemExit(main())
