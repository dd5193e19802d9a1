"""``moremouse-app``: the browser app (``pip install 'moremouse[app]'``, docs/app.md).

* :mod:`moremouse.app.adapter`: what the app needs from :mod:`moremouse.reconstruct` (uploads to an
  ``input=``, the app's choices to a ``ReconstructConfig``, the mask preview, a reporting run,
  what an output folder holds); no Gradio;
* :mod:`moremouse.app.callbacks`: the page's callbacks as plain functions (no Gradio);
* :mod:`moremouse.app.ui`: the Gradio page; :mod:`moremouse.app.cli`: the console script.
"""
