"""Experiments on the eye model, each a function returning a JSON-ready dict."""
