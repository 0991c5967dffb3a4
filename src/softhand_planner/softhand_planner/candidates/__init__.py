"""Grasp candidates (paper Sect. 6): MVBB decomposition of an object, hand poses per box, collision checks."""
