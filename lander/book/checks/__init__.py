"""The checks of the built book (the rules are in :mod:`.cli`): a static scan for external
resources (:mod:`.offline_check`) and every page in headless Chromium (:mod:`.browser_check`,
:mod:`.browser_rules`). Run as ``python -m lander.book.checks offline|browser DIR``."""
