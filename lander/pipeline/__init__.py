"""The pipeline: parallel tasks, the stage framework, the stages of sections 3-4 and the
study beyond the paper, verification. Importing it registers every stage, in order."""

from lander.pipeline import stages, study  # noqa: F401 - registers the stages
