"""The tracking layer: a source through the decoder and the filter, for service and commands."""
