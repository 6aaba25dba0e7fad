"""Chapter 9 (why our numbers differ from the paper's): its figures, tables and prose
(:mod:`.figures`), the touchdown branches (:mod:`.touchdown`), the followers
(:mod:`.followers`) and the closing table (:mod:`.closing`)."""
