"""Coverage-guided fuzzing of the toolkit's artefact readers and of the C runtime (``make fuzz``).

The Python harnesses (``fuzz_experiments``, ``fuzz_response``, ``fuzz_plan``, ``fuzz_controller``)
each expose ``check(data)``: the fuzz input written to a file and given to the commands that read
it, in-process, with the command line's error contract asserted (:mod:`fuzz._cli`). ``check``
needs no atheris, so ``tests/test_fuzz.py`` replays the committed corpora with it; atheris is
imported only to fuzz (``python -m fuzz.fuzz_plan``). See ``fuzz/README.md``.
"""
