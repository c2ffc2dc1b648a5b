"""``python -m el_bringup.cli``: what ``scripts/el`` runs."""
import sys

from el_bringup.cli import main

sys.exit(main())
