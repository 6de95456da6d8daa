"""The ermrl.sb3 algorithms, under the names they had when they all lived here: AN2N's in
an2n.py, PER's and LAP's in prioritised.py, what they share in base.py."""

from ermrl.sb3.an2n import ERMDDPG, ERMSAC, ERMTD3
from ermrl.sb3.prioritised import PERDDPG, PERSAC, PERTD3, prioritised_critic_loss

__all__ = ["ERMDDPG", "ERMSAC", "ERMTD3", "PERDDPG", "PERSAC", "PERTD3", "prioritised_critic_loss"]
