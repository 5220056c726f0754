"""Demonstrations: the scripted waypoint expert (source demos) and, on top of it, MimicGen-style generation."""
