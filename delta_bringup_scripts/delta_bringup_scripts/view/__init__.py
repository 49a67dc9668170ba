"""Seeing the robot: the 3-D scene (Foxglove ``SceneUpdate`` / ``FrameTransforms``, RViz markers),
the live Foxglove WebSocket view of the running suite and the same view of a bag."""
