"""The reproduction report and its grading: the verdict rules (:mod:`.verdicts`), every claim
(:mod:`.claims`), the report's tables (:mod:`.report`), the verdicts at both training
lengths (:mod:`.lengths`), the provenance of every stage (:mod:`.provenance`), and the
records that several chapters grade (:mod:`.online_effect`, :mod:`.sensitivity`)."""
