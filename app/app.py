"""The flutterlab app: ``panel serve app/app.py`` (same app as ``flutterlab serve``)."""

from flutterlab.ui.app import configure, create_app

configure()
create_app().servable(title="flutterlab")
