"""The plant: a MuJoCo arm that behaves as a torque-controlled robot (Baxter in torque mode)."""

from ppc_gym.plant.model import load_model, payload_inertia, set_payload
from ppc_gym.plant.sim import Plant

__all__ = ["Plant", "load_model", "payload_inertia", "set_payload"]
