"""One module per `flatdisc` subcommand; each has ``register(subparsers)`` that adds its
parser and sets ``func`` to a function taking the parsed arguments and returning the
exit code. Library imports are at module level (the package itself already loads SymPy
and SciPy, so deferring them saved nothing); only matplotlib is loaded lazily, by the figures."""
