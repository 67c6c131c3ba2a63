"""The wire contract between sites: typed messages (`messages`), the frame codec (`codec`),
ZeroMQ sockets (`transport`, the only module that imports zmq), the clock offset (`clock`),
the session layout (`layout`) and recordings (`recording`). Imports nothing else of gazelink."""
