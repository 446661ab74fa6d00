"""Load-altering attacker: static step attack answering each PMU frame."""
