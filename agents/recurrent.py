"""An LSTM policy for RecurrentPPO whose training pass calls the LSTM once per segment.

sb3-contrib's ``RecurrentActorCriticPolicy._process_sequence`` runs the LSTM over a
minibatch's padded sequences in one call only when no sequence starts an episode inside
it; otherwise it loops over every time step in Python (one LSTM call per step, forward
and backward), to zero the state of the sequences that start an episode at that step.
With 600-step episodes about a fifth of the 128-step minibatches of the shipped configs
contain a start, and that loop was most of a RecurrentPPO run's training time.

:class:`SegmentedMlpLstmPolicy` computes the same recurrence: the state is multiplied
by ``1 - episode_start`` before the step of each time index where some sequence starts
an episode, and the stretches between such indices go through the LSTM in one call
each (usually one or two calls a minibatch instead of up to ``batch_size``). The result
equals the stepwise loop's to rounding (``tests/test_recurrent_policy.py`` compares the
outputs, states and gradients with sb3-contrib's own method), and rollouts, where the
sequences have length 1, do exactly what sb3-contrib does. The saved model names this
class; rl-zoo3 trains the stock ``MlpLstmPolicy`` from the same config, the same model.
"""

from __future__ import annotations


def process_segments(features, lstm_states, episode_starts, lstm):
    """``(lstm_output, (hidden, cell))`` of ``lstm`` over ``features`` (padded batch,
    ``n_seq`` sequences of equal length, sequence-major as sb3-contrib lays them out),
    the state reset where ``episode_starts`` is 1, as
    ``RecurrentActorCriticPolicy._process_sequence`` defines it."""
    import torch as th

    n_seq = lstm_states[0].shape[1]
    seq = features.reshape((n_seq, -1, lstm.input_size)).swapaxes(0, 1)   # (L, n_seq, F)
    starts = episode_starts.reshape((n_seq, -1)).swapaxes(0, 1)            # (L, n_seq)
    resets = th.nonzero(th.any(starts != 0.0, dim=1)).flatten().tolist()
    hidden, cell = lstm_states
    pieces, begin = [], 0
    for t in resets + [seq.shape[0]]:
        if t > begin:
            out, (hidden, cell) = lstm(seq[begin:t], (hidden, cell))
            pieces.append(out)
        if t < seq.shape[0]:
            keep = (1.0 - starts[t]).view(1, n_seq, 1)
            hidden, cell = keep * hidden, keep * cell
        begin = t
    output = pieces[0] if len(pieces) == 1 else th.cat(pieces)
    return th.flatten(output.transpose(0, 1), start_dim=0, end_dim=1), (hidden, cell)


_CLASS = {}


def segmented_policy_class():
    """:class:`SegmentedMlpLstmPolicy`, built on first use (sb3-contrib is optional)."""
    if "cls" not in _CLASS:
        from sb3_contrib.ppo_recurrent.policies import MlpLstmPolicy

        class SegmentedMlpLstmPolicy(MlpLstmPolicy):
            """sb3-contrib's ``MlpLstmPolicy`` with :func:`process_segments` as its
            recurrence (the same maths, one LSTM call per segment)."""

            _process_sequence = staticmethod(process_segments)

        SegmentedMlpLstmPolicy.__qualname__ = "SegmentedMlpLstmPolicy"
        SegmentedMlpLstmPolicy.__module__ = __name__
        _CLASS["cls"] = SegmentedMlpLstmPolicy
    return _CLASS["cls"]


def __getattr__(name: str):
    # a saved model names agents.recurrent.SegmentedMlpLstmPolicy: loading it resolves
    # the name here (PEP 562) without importing sb3-contrib at import time
    if name == "SegmentedMlpLstmPolicy":
        return segmented_policy_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# the policy names of the configs this module replaces (their training is the same)
SEGMENTED = {"MlpLstmPolicy": segmented_policy_class}
