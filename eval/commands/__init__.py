"""The command line's commands, one module per family (``eval.cli`` parses and dispatches):
``data`` (demos, arrays, train-policy, train-wm, eval-wm, convert-checkpoint), ``evaluate`` (eval,
suites, videos, rollouts), ``simulator`` (check-sim, compare-gradients), ``info`` (report, signals);
``common`` holds what they share (limits, path and seed checks, provenance, the run options)."""
