"""The math core: frames, kinematic models, identification, ISO 9283, vision, errors.

Nothing here knows about cells, steps, notebooks or the simulator; everything above uses it.
"""
