"""Rehearsals: a grasp played in a private copy of the world, the ranked choice, the worker pool and
the dry run."""
