"""The commands: one module per verb of the ``mapper-pbt`` CLI, above every layer of the library.

``train``, ``check``, ``eval``, ``render``, ``policy``, ``report`` and ``maps`` each hold their verb's
``main(args)``; ``bench`` holds every benchmark, one module per ``bench`` subcommand (``env``, ``train``,
``population``, ``eval``, ``render``), each with its measurement and its ``main(args)``. A command reads its
arguments, calls the library (the layers below: analysis, evaluation, population, learning, world, results,
config) and prints what the user sees; the library imports no command, so the world, the population and the
evaluation know nothing of argparse namespaces or output lines. The parser itself is :mod:`mapper_pbt.cli`, which
imports a command's module only when that command runs (``--help`` and light commands stay fast).
"""
