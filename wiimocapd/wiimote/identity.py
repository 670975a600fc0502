"""Which HID devices are Wii Remotes: Nintendo's ids and names, and the matcher built on them.

Pure. The transports are controller-neutral; whatever enumerates or simulates a Wii Remote takes
its identity from here [XD, K ``wiimote_init_set_type``, CE].
"""

from __future__ import annotations

from wiimocapd.transports.base import BUS_BLUETOOTH, DeviceInfo

__all__ = [
    "NAME_RVL_CNT_01",
    "NAME_RVL_CNT_01_TR",
    "PRODUCT_RVL_CNT_01",
    "PRODUCT_RVL_CNT_01_TR",
    "VENDOR_NINTENDO",
    "WIIMOTE_PRODUCTS",
    "is_wii_remote",
    "wiimote_info",
]

VENDOR_NINTENDO = 0x057E
PRODUCT_RVL_CNT_01 = 0x0306  # Wii Remote (Gen 1 / early RVL-036) [XD]
PRODUCT_RVL_CNT_01_TR = 0x0330  # Wii Remote Plus, shared with the Wii U Pro Controller [XD, K]
WIIMOTE_PRODUCTS = (PRODUCT_RVL_CNT_01, PRODUCT_RVL_CNT_01_TR)
NAME_RVL_CNT_01 = "Nintendo RVL-CNT-01"
NAME_RVL_CNT_01_TR = "Nintendo RVL-CNT-01-TR"
_TR = "RVL-CNT-01-TR"
_UC_SUFFIX = "-UC"  # Wii U Pro Controller "Nintendo RVL-CNT-01-UC" [K wiimote_init_set_type]
_BALANCE_BOARD = "RVL-WBC-01"  # also product 0x0306 [K]


def is_wii_remote(product_id: int, name: str) -> bool:
    """True for a Wii Remote or Wii Remote Plus; False for the Wii U Pro and the Balance Board.

    0x0330 is shared by the -TR remote and the -UC Pro Controller, so the name decides, as the
    kernel and Cemu do [K wiimote_init_set_type, CE]; an unrecognised 0x0330 name is a remote [K].
    """
    if _BALANCE_BOARD in name:
        return False
    if product_id == PRODUCT_RVL_CNT_01:
        return True
    if product_id == PRODUCT_RVL_CNT_01_TR:
        return _TR in name or not name.rstrip().endswith(_UC_SUFFIX)
    return False


def is_wii_remote_info(info: DeviceInfo) -> bool:
    """:func:`is_wii_remote` on a DeviceInfo (a Nintendo vendor id is required too)."""
    return info.vendor_id == VENDOR_NINTENDO and is_wii_remote(info.product_id, info.name)


def wiimote_info(*, plus: bool = False, serial: str = "", path: str = "",
                 driver: str = "") -> DeviceInfo:
    """The DeviceInfo of a Wii Remote (``plus``: an RVL-CNT-01-TR) over Bluetooth."""
    return DeviceInfo(name=NAME_RVL_CNT_01_TR if plus else NAME_RVL_CNT_01,
                      vendor_id=VENDOR_NINTENDO,
                      product_id=PRODUCT_RVL_CNT_01_TR if plus else PRODUCT_RVL_CNT_01,
                      bus=BUS_BLUETOOTH, serial=serial, path=path, driver=driver)
