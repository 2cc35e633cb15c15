"""The wire: the one versioned message envelope, its strict decoding, HMAC sealing and the swarm key.

* ``messages`` -- validation, fast checks, sealing (``Sealer``), opening (``Opener``), keys.

Depends on :mod:`swarmrt.core` only.
"""
