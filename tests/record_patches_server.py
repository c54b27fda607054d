"""The app served like ``flutterlab serve``, with every PATCH-DOC message it makes written to a file.

Run by ``test_browser_channel.py`` in a subprocess (a served Panel app changes global Panel and
Bokeh state that later tests in the same process must not see):

    python tests/record_patches_server.py --port PORT --address 127.0.0.1 --log LOG

(``flutterlab.ui.testing.AppServer(how="script", script=...)`` starts it that way.)

Each line of LOG is JSON: ``{"caller": module, "events": [...]}``, where ``caller`` is the first
module outside ``bokeh.protocol`` that asked for the message, i.e. which channel made it.
"""

import importlib
import json
import sys
import threading


def record_patches(path):
    mod = importlib.import_module("bokeh.protocol.messages.patch_doc")
    cls = mod.patch_doc
    original = cls.__dict__["create"]
    out = open(path, "a", buffering=1)
    lock = threading.Lock()

    def create(klass, events, use_buffers=True, **metadata):
        f = sys._getframe(1)
        while f is not None and f.f_globals.get("__name__", "").startswith("bokeh.protocol"):
            f = f.f_back
        caller = f.f_globals.get("__name__", "?") if f is not None else "?"
        names = [f"{type(e).__name__}:{getattr(e, 'attr', '')}:{type(getattr(e, 'model', None)).__name__}"
                 for e in events]
        with lock:
            out.write(json.dumps({"caller": caller, "events": names}) + "\n")
        return original.__func__(klass, events, use_buffers=use_buffers, **metadata)

    cls.create = classmethod(create)


def main():
    import argparse

    ap = argparse.ArgumentParser(description="serve the app and log every PATCH-DOC message it makes")
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--address", default="127.0.0.1")
    ap.add_argument("--log", required=True, help="JSON-lines file the messages are appended to")
    a = ap.parse_args()
    record_patches(a.log)
    from flutterlab.ui.serve import serve

    return serve(port=a.port, address=a.address, warm=False)


if __name__ == "__main__":
    sys.exit(main())
