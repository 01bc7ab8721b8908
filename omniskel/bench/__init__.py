"""The benchmarks, one module per `omniskel bench` command: commands that print figures, never timed assertions.

They ship with the package so an installed service can be measured where it runs; what only a benchmark needs
(httpx for `bench serve`) is a dev dependency, imported inside the benchmark.
"""
