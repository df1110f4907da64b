# @package _global_
# Preset "tiny". Each room owns one top-level section below; edit only your own.
preset_name: tiny
