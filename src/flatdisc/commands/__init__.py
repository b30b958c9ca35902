"""One module per `flatdisc` subcommand; each has ``register(subparsers)`` that adds its
parser and sets ``func`` to a function taking the parsed arguments and returning the
exit code. ``flatdisc`` and :mod:`flatdisc.api` load their names lazily and ``--version``
builds no parser, so these modules are imported only for a command; matplotlib is loaded
by the figures when one is drawn, python-control only to compute a gain or convert a result."""
