"""What every chapter uses: the captioned tables (:mod:`.layout`), the CSV beside every table
and figure (:mod:`.datafiles`), the figure helpers and captions (:mod:`.figure_base`), the
schematics' drawing kit (:mod:`.schematic_base`) and the words of a verdict
(:mod:`.verdict_words`)."""
