"""The world the emulated radars see and the scenarios are judged against: people walking paths, static clutter, the
arm the ring rides on, and the ground truth of all of it.

`scene.Scene` holds a scene (its long docstring gives the frames and the physics); `poses`, `paths` and `bodies`
are what it is made of, `sensing` what a module makes of the echoes, `catalog` the named scenes (`make_scene`).
The emulators render a scene and the judge reads its truth, so it sits below both and imports neither.
"""
