"""Deployable forms of a trained model (`nnpid export`): model JSON, ONNX and C99."""
