"""The bus recording, ``DIR/bus.mcap``: every message of a run as sent, and what can be done with it.

- :mod:`deploy.bag.schema`: the file's conventions (channels, times, metadata) and a JSON schema per message
  type, generated from ``common.messages``;
- :mod:`deploy.bag.record`: the writer, the tap of ``remanip simulate``'s in-memory bus, and the recorder
  process of ``remanip run`` (a Zenoh subscriber to ``remanip/<robot>/**``);
- :mod:`deploy.bag.read`: a recording read back and checked (truncated, foreign, another schema version);
- :mod:`deploy.bag.replay`: one node re-run on its recorded inputs, its outputs compared message by message;
- :mod:`deploy.bag.publish`: a recording played back onto a live Zenoh bus.

docs/operations.md, "Recording and replaying the bus"; docs/messages.md, "The bus recording".
"""
