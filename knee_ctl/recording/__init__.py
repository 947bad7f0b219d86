"""The run's recording: ``run.mcap``, written while the run goes, and the same channels live
over the Foxglove WebSocket protocol (docs/recordings.md).

- ``channels``: the topics, their JSON Schemas (units in the field names and descriptions)
  and the messages built from the DPM's samples;
- ``scene``: the 3D scene (``foxglove.SceneUpdate``) and the joints' frames
  (``foxglove.FrameTransforms``) from a state;
- ``writer``: ``Recording``, the one writer the recorder process and the lockstep both use;
- ``read``: reads a run.mcap back, a finished one or what a killed run left;
- ``picture``: the recorded scene drawn with matplotlib from its SceneUpdate messages.
"""
