"""A real RTSP server (GStreamer's gst-rtsp-server from Debian, through its Python binding) serving a test
picture (--source, a GStreamer source) as motion JPEG on rtsp://127.0.0.1:PORT/test, as a network camera
(the Gen3's wrist camera is one) would. Stops by itself after --seconds.

usage: rtsp_server.py --port PORT --source "videotestsrc ..." [--seconds S]
"""

import argparse

import gi

gi.require_version("Gst", "1.0")
gi.require_version("GstRtspServer", "1.0")
from gi.repository import GLib, Gst, GstRtspServer  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--seconds", type=float, default=60.0)
    # The GStreamer source of the served picture: the Rust test hands its own, so both tests show one picture.
    ap.add_argument("--source", required=True)
    args = ap.parse_args()
    Gst.init(None)
    server = GstRtspServer.RTSPServer()
    server.set_address("127.0.0.1")
    server.set_service(str(args.port))
    factory = GstRtspServer.RTSPMediaFactory()
    factory.set_launch(
        f"( {args.source} ! video/x-raw,format=I420,width=320,height=240,framerate=15/1 "
        "! jpegenc ! rtpjpegpay name=pay0 pt=96 )"
    )
    factory.set_shared(True)
    server.get_mount_points().add_factory("/test", factory)
    if server.attach(None) == 0:
        raise SystemExit(f"cannot listen on 127.0.0.1:{args.port}")
    print("serving", flush=True)
    loop = GLib.MainLoop()
    GLib.timeout_add(int(args.seconds * 1000), loop.quit)
    loop.run()


if __name__ == "__main__":
    main()
