"""The synthesizer's defaults, in one place: the CLI, the server, a session, replay and the renderer
take them from here (the demo too).  No imports, so ``--help`` stays quick."""

WIDTH, HEIGHT = 640, 480  # output size
SIZE = f"{WIDTH}x{HEIGHT}"  # as ``--size`` / NINEBYTE_SIZE write it
ANTIALIAS = "fxaa"
HOST, PORT = "127.0.0.1", 9999  # where ``serve`` listens
IDLE_TIMEOUT_S = 10.0  # seconds without a byte before a session ends
HANDSHAKE_TIMEOUT_S = 5.0  # seconds a peer has to send its session header
MAX_SESSIONS = 16  # sessions rendered at once; one more is refused BUSY
VMC_PORT = 39539  # what VMC receivers (VSeeFace ...) listen on unless told otherwise (``--vmc HOST:PORT``)
