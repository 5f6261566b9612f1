"""The repository's benchmarks, one module each, run from the repository root as ``python -m benchmarks.NAME``.

Each module has ``main(argv=None) -> int``, prints one JSON document and writes it (with a
``"provenance"`` record, see :mod:`redsdf.provenance`) to ``--output`` (default
``benchmarks/results/NAME.json``), with its plot beside it (same name, ``.png``). The two
benchmarks an installed library can run without this repository are ``redsdf bench
extrapolation`` and ``redsdf bench safe-rl``; they are not repeated here. See benchmarks/README.md.
"""
