#!/bin/sh
# Regenerate the bundled sample videos and their exact truth (deterministic for a given
# fishtrack version). Run from anywhere:  sh sample_videos/make.sh
#
#   straight.avi      the swimmer model at B = 0 (straight swim from rest), 640x480, 10 s
#   arc.avi           a steady counter-clockwise arc of radius 0.35 m, 640x480, 8 s
#   colour_robot.avi  a red robot on a blue, rippling tank: the model at B = 1.2, 480x360, 8 s
#
# Each VIDEO.avi comes with VIDEO.truth.csv (points.csv columns) and VIDEO.truth.json
# (scene parameters and true kinematics). arc and colour_robot keep the older whole-body
# bias bend (bias_bend=whole-body) so that their frames stay as committed.
set -e
cd "$(dirname "$0")"
fishtrack synth straight.avi --preset from-model --bias 0 --seed 1 \
    --set width_px=640 --set height_px=480 --set n_frames=300 --set heading0_deg=20 --set noise_std=1.0
fishtrack synth arc.avi --preset arc --seed 2 --set bias_bend=whole-body \
    --set width_px=640 --set height_px=480 --set n_frames=240 --set noise_std=1.0
fishtrack synth colour_robot.avi --preset from-model --bias 1.2 --seed 3 --set bias_bend=whole-body \
    --set width_px=480 --set height_px=360 --set n_frames=240 --set heading0_deg=-60 \
    --set background_rgb=40,80,170 --set fish_rgb=205,45,40 --set fin=truncated --set fin_span_frac=1.1 \
    --set caustics=0.2 --set caustics_scale_px=100
