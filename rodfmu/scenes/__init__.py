"""Scene catalogues shared by the tests and the benchmarks (:mod:`rodfmu.scenes.hard_cases`)."""
