"""The PettingZoo game (parallel and AEC) and the single-agent Gymnasium view."""
