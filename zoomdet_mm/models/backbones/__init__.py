"""Backbone wrappers: LZU's feature unzoom around any mmdet backbone."""
from .lzu import LZUBackbone

__all__ = ['LZUBackbone']
