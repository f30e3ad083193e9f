"""Reports that gather the outputs of several pipeline steps (``pipeline.py run``)."""
