"""The Rehap webapp: REST API, accounts, persistence, runs and live push (DESIGN §8).

``create_app(settings)`` (``app.py``) builds the FastAPI application;
``rehap web`` serves it, ``rehap users`` manages accounts, ``rehap up``
starts the simulator, the gateway and the webapp together.
"""
