# @package _global_
# Preset "paper". Each room owns one top-level section below; edit only your own.
preset_name: paper
