"""Each method's switches (training/variants.py) are what its module's docstring says (training/pwd.py, svl.py, ...)."""

import pytest

from training import compare
from training.core.learner import Learner
from training.variants import EXTENSIONS, FAMILIES, PAPER, VARIANTS

# pretrain phase?, then the pretraining weights (critic TD, L2, actor's -Q, actor's BC), then MARLwD's online BC.
PROMISED = {
    "pwd": (1, 1, 1, 1, 1, 0),
    "pwd_no_bc": (1, 1, 1, 1, 0, 0),  # the actor pretrained with -Q alone
    "pwd_no_rl": (1, 1, 1, 0, 1, 0),  # the actor pretrained with beta * BC alone, the critic still is
    "pwd_no_overfitting": (1, 1, 0, 1, 1, 0),  # the critic pretrained without the L2 term
    "svl": (1, 0, 0, 0, 1, 0),  # the actor alone, supervised
    "maddpg": (0, None, None, None, None, 0),  # no pretraining (its weights there are never used)
    "marlwd": (0, None, None, None, None, 1),  # no pretraining; Q-filtered BC on demonstrations online
    "pwd_online_bc": (1, 1, 1, 1, 1, 1),  # not the paper's: PwD's pretraining, then MARLwD's online term
}


def test_the_variants_are_the_promised_ones():
    assert set(VARIANTS) == set(PROMISED)


def test_the_paper_set_leaves_the_extensions_out():
    """``training.compare``'s default and the study train the paper's seven; an extension only when named."""
    assert set(PAPER) == set(PROMISED) - {"pwd_online_bc"} and set(VARIANTS) - set(PAPER) == set(EXTENSIONS)
    assert set(compare.DEFAULT_VARIANTS) == set(PAPER)
    assert set(FAMILIES["training.pwd"]) == {"pwd", "pwd_no_bc", "pwd_no_rl", "pwd_no_overfitting", "pwd_online_bc"}
    assert set().union(*FAMILIES.values()) == set(VARIANTS)  # every method has an entry point of its own


@pytest.mark.parametrize("name", sorted(PROMISED))
def test_switches_and_the_weights_they_give(name):
    pretrain, critic, l2, rl, bc, online_demo = PROMISED[name]
    s = VARIANTS[name]
    assert float(s.pretrain) == pretrain and float(s.online_demo) == online_demo
    if pretrain:
        w = Learner.weights(s, "pretrain")
        assert (float(w.critic), float(w.l2), float(w.rl), float(w.bc)) == (critic, l2, rl, bc)
        assert float(w.qfilter) == 0.0 and float(w.demo) == 0.0
    online = Learner.weights(s, "online")  # every method trains online as MADDPG, MARLwD adding its BC term
    assert online.l2 is None and (float(online.critic), float(online.rl)) == (1.0, 1.0)
    assert float(online.bc) == online_demo and float(online.demo) == online_demo
