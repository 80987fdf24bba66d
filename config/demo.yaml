# qdslam-server on the synthetic sequence scripts/demo generates (paths relative to the repository
# root, the folder scripts/demo runs in). The recording is replayed at its frame rate, as a camera
# would deliver it, on the loopback interface only; when it ends the server finishes the
# exploration (final dense cloud published on /demo/dense_cloud), saves map and cloud, and exits 0.
source:
  kind: dataset
  path: out/demo/sequence
  pace: realtime
transport:
  namespace: demo
  loopback_only: true        # the demo never talks to the network
integrations:
  openigtlink:               # 3D Slicer: OpenIGTLinkIF, client to localhost:18944 (docs/integrations.md)
    enabled: true
    bind: 127.0.0.1
  viewer:                    # the browser view: open http://127.0.0.1:8088/ (docs/integrations.md)
    enabled: true
    bind: 127.0.0.1
    port: 8088
output:
  directory: out/demo/server
  save_map_on_exit: true
  save_cloud_on_exit: true
slam:
  postprocess:
    outlier_filter: fast_sor
    denoiser: fast_mls
