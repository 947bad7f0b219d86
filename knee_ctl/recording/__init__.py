"""The run's recording: ``run.mcap``, written while the run goes, and the same channels live
over the Foxglove WebSocket protocol (docs/recordings.md).

- ``json_schemas``: the channels' JSON Schemas (units in the field names and descriptions),
  shared with the export's export.mcap;
- ``channels``: the topics and the messages built from the DPM's samples;
- ``scene``: the 3D scene (``foxglove.SceneUpdate``) and the joints' frames
  (``foxglove.FrameTransforms``) from a state;
- ``mcap_writer``: ``Recording``, the one writer the recorder process and the lockstep both use;
- ``mcap_reader``: reads a run.mcap back, a finished one or what a killed run left;
- ``picture``: the recorded scene drawn with matplotlib from its SceneUpdate messages.
"""
