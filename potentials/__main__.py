"""``python -m potentials``: the commands of the package."""

print(
    "potentials commands:\n"
    "  python -m potentials.collect   make offline datasets (Minari format)\n"
    "  python -m potentials.fit       fit a shaping potential (causal, cql, trex)\n"
    "  python -m potentials.diagnose  RCIT confounding diagnostics per observation dim\n"
    "  python -m potentials.exact     exact finite-CMDP reference (--report)\n"
    "  python -m potentials.demo      the whole path in seconds (data, fit, shaped SAC)"
)
