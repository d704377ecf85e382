"""The suite's command-line tools and the machinery they run: not tests (pytest collects none of
these), but what a user or a reviewer runs against the spec suite.

    audit.py               cvp-audit: a third-party variant against the spec suite -> a conformance report
    agent_audit.py         the deep agents' clauses (end point, one-step) that cvp-audit --agent runs
    skeletons.py           cvp-audit --new: a variant's skeleton that conforms as written
    audit_examples.py      python -m spec_tests.tools.audit_examples: the example variants' reports/audit/
    conformance_report.py  cvp-spec-report: reports/spec/conformance.md from a spec run's results file
    semi_gradient_bias.py  python -m spec_tests.tools.semi_gradient_bias: reports/spec/semi_gradient_bias.md
    bad_inputs.py          python -m spec_tests.tools.bad_inputs: every malformed input, before and after
    train_bad_inputs.py    its cvp-train rows (runs ``python -m impls.train`` in a subprocess; imports
                           nothing of the project, so it measures any checkout)

The test-side library they share with the spec tests (strategies, checks, tolerances, marks, the
counter-examples, the deep-variant loaders) stays in ``spec_tests/``: tools import it, never the
reverse.
"""
