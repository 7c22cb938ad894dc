"""The benchmarks: `bench_NAME.py` modules with `run(quick) -> dict`, run by `cullreplant bench` (see README.md).

A package so that an installed wheel carries them: `cullreplant bench` needs no source checkout."""
