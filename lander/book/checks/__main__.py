"""``python -m lander.book.checks offline|browser DIR`` (:func:`lander.book.checks.cli.main`)."""

from lander.book.checks.cli import main

raise SystemExit(main())
