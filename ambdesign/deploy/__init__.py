"""``amb deploy``: the runtime controller as generated C (issue 17).

- :mod:`.spec`: the controller's blocks read from the artefacts, in the simulator's realisation;
- :mod:`.codegen`: the C99 library, its README and Makefile;
- :mod:`.binding`: compile it and load it with ctypes (tests, benchmarks);
- :mod:`.simblock`: the compiled ``amb_step`` in closed loop with the truth plant;
- :mod:`.cli`: :func:`~ambdesign.deploy.cli.deploy_command`.
"""
