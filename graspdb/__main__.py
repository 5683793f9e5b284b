"""``python -m graspdb …`` = the ``graspdb`` console script (how ``graspdb serve`` starts its
workers: the same interpreter, no dependence on where pip put the script)."""
import sys

from graspdb.cli import main

sys.exit(main())
