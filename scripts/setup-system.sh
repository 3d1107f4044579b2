#!/usr/bin/env bash
# Debian packages the build and the tests need: Chromium for the teleop page's headless-browser test;
# GStreamer for `camera run` (its development files to build it, the base and good plugins for test patterns,
# JPEG and RTSP, and the RTSP server library with its Python binding, which the camera test serves from);
# the bad plugins for video features (av1dec through libaom, openh264, the AV1/H.264 parsers: `video/`);
# FFmpeg's libraries, which torchcodec (LeRobot's video reader, tests/lerobot.rs) loads from the system;
# iproute2 for `ip netns` (the two-host runs) and `ss` (tests/stalled_subscriber.rs reads a socket's queue).
set -euo pipefail
packages=(
  chromium
  pkg-config libgstreamer1.0-dev libgstreamer-plugins-base1.0-dev
  gstreamer1.0-plugins-base gstreamer1.0-plugins-good gstreamer1.0-rtsp
  gir1.2-gst-rtsp-server-1.0 python3-gi
  gstreamer1.0-plugins-bad ffmpeg
  iproute2
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  sudo=""
  [ "$(id -u)" = 0 ] || sudo=sudo
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
