"""Tiger (domains/tiger.py) written as tables: a :class:`airec_jax.TabularDomain`.

States: 0 tiger left, 1 tiger right, 2 done (terminal: opening a door ends the episode).
Actions: 0 listen, 1 open left, 2 open right. Observations: 0 hear left, 1 hear right
(0 after opening, as the hand-written Tiger). Listening costs 1 and is right with
probability ``accuracy``; opening gives +10 (no tiger) or -100 (tiger).

Under the same keys it plays the hand-written Tiger's episodes draw for draw
(tests/model/test_tabular.py checks every action, observation, reward and search
statistic): TabularDomain inverts each uniform on the likeliest outcome first, so a listen
is right when u < accuracy, as ``Tiger._listen``; the initial side is u < 0.5 (left), as
``randint_from(u, 2)``; and its local move draws the fresh observation from
``fold_in(key, 1)``, as ``Tiger.local_move``.

    airec run --domain examples.tabular_tiger:tabular_tiger --sims 64 --episodes 20
"""
import numpy as np

import airec_jax

LISTEN, OPEN_LEFT, OPEN_RIGHT = 0, 1, 2
LEFT, RIGHT, DONE = 0, 1, 2


def tables(accuracy=0.85):
    """(transition [3, 3, 3], observation [3, 3, 2], reward [3, 3], initial [3],
    terminal [3]) of Tiger."""
    T = np.zeros((3, 3, 3))
    for s in (LEFT, RIGHT):
        T[s, LISTEN, s] = 1.0                      # the tiger stays
        T[s, OPEN_LEFT, DONE] = T[s, OPEN_RIGHT, DONE] = 1.0
    T[DONE, :, DONE] = 1.0                         # never used: the episode has ended
    O = np.zeros((3, 3, 2))
    O[LISTEN, LEFT] = (accuracy, 1 - accuracy)
    O[LISTEN, RIGHT] = (1 - accuracy, accuracy)
    O[LISTEN, DONE] = (1.0, 0.0)
    O[OPEN_LEFT, :, 0] = O[OPEN_RIGHT, :, 0] = 1.0   # "hear left" after opening
    R = np.array([[-1.0, -100.0, 10.0],            # tiger left
                  [-1.0, 10.0, -100.0],            # tiger right
                  [0.0, 0.0, 0.0]])
    initial = np.array([0.5, 0.5, 0.0])
    terminal = np.array([False, False, True])
    return T, O, R, initial, terminal


def tabular_tiger(accuracy=0.85, discount=0.95, max_steps=100):
    """The tabular Tiger (a factory: ``--domain examples.tabular_tiger:tabular_tiger``)."""
    T, O, R, initial, terminal = tables(accuracy)
    return airec_jax.TabularDomain(
        T, O, R, initial, discount=discount, max_steps=max_steps, terminal=terminal,
        name="tabular_tiger", action_names=("listen", "open left", "open right"),
        state_names=("tiger left", "tiger right", "done"))


TIGER = tabular_tiger()       # an instance: ``--domain examples.tabular_tiger:TIGER``
