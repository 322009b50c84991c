"""The web participant's files, served by the relay on its own port (`static_files`).

`static/` holds the page and its ES modules (package data, no build step);
`static/face/` is the face renderer. Serving uses only the standard library
and websockets' HTTP handling, so the relay still installs no GL, audio or
recogniser packages.

Why a participant lives under `server/`: the page is a participant, as
`client/call` is (it captures, recognises, sends FUs and draws the face),
but it runs in the browser, and what hands it to the browser is the relay.
Shipped with the relay, as the relay's own package data, it lets a relay
alone serve a call page: the relay's Docker image (the core's dependencies
only) serves it, and the relay finds the files with `importlib.resources`
in its own package. Under `client/` the relay would have to import a client
package to find them (the relay imports no client code) or reach into
another package's folder by path. What the page takes from the Python side
is exported into `static/` and checked in, kept fresh by the tests: the
face (``lipsynch face --export-web``) and the recogniser's weights (the
exporter, ``python -m lipsynch.client.training.web_model``).
"""
