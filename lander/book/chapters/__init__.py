"""One module per chapter, named as its notebook (``notebooks/01_environment.py`` ->
:mod:`.ch01_environment`): that chapter's figures, tables and computed sentences."""
