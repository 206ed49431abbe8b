"""Parameter counts against Table 8.1 and the per-feature deltas of Table 10.4.

Counted with `jax.eval_shape` (no compile, no weights materialised), for a 16x16 map. The
thesis's deltas (+25.8 k for the 73-channel extended encoding, +560 for the reserved-cell
channel, +45.4 k for four stacked frames) imply 560 parameters per input channel in UECD
(3x3 input conv to C1 = 48: 432, entity token projection to d_model = 128: 128) and a
27-channel base, which is the width Table 8.1's counts refer to.
"""

import pytest

from jaxrts.nets import ARCHITECTURES, TABLE_8_1_PARAMS, count_params


@pytest.mark.parametrize("arch", ARCHITECTURES)
def test_table_8_1_within_3_percent(arch):
    n = count_params(arch, (1, 16, 16, 27))
    ref = TABLE_8_1_PARAMS[arch]
    assert abs(n / ref - 1) < 0.03, (arch, n, ref)


def test_uecd_per_input_channel_deltas():
    base = count_params("uecd", (1, 16, 16, 27))
    per_channel = count_params("uecd", (1, 16, 16, 28)) - base
    assert per_channel == 560  # reserved-cell channel: Table 10.4's +560
    extended = count_params("uecd", (1, 16, 16, 73)) - base
    assert extended == 46 * 560 and abs(extended - 25_800) < 100  # +25.8 k
    stacked = count_params("uecd", (1, 16, 16, 4 * 27)) - base
    assert stacked == 81 * 560 and abs(stacked - 45_400) < 100  # +45.4 k


def test_feature_deltas_of_table_10_4():
    base = count_params("uecd")
    # SPP critic: +81.9 k (64 channels x 20 extra bins x 64)
    assert count_params("uecd", spp=True) - base == 64 * 20 * 64
    # Triple value heads: +137.7 k (two more U-Net critics)
    assert abs(count_params("uecd", value_heads=("shaped", "sparse", "cost")) - base - 137_700) < 100
    # HL-Gauss: +16.5 k (the critic's output layer has 255 units instead of 1)
    assert count_params("uecd", hl_gauss=True) - base == 64 * 254 + 254


def test_map_size_does_not_change_the_count():
    assert count_params("uecd", (1, 9, 8, 27)) == count_params("uecd", (1, 32, 32, 27))
    assert count_params("impala_entity", (1, 15, 14, 27)) == count_params("impala_entity")


def test_unknown_architecture_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown architecture 'resnet'"):
        count_params("resnet")
