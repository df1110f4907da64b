# @package _global_
# Preset "cpu". Each room owns one top-level section below; edit only your own.
preset_name: cpu
