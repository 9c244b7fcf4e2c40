from .fovea_fcos_head import FoveaFCOSHead

__all__ = ['FoveaFCOSHead']
