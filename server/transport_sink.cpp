// DDS options from the server config (see transport_sink.hpp).
#include "server/transport_sink.hpp"

namespace qdslam::server {

transport::DdsOptions dds_options(const TransportConfig& c) {
  transport::DdsOptions o;
  o.domain_id = c.domain_id;
  o.topic_namespace = c.topic_namespace;
  o.profile_file = c.profile_file;
  o.participant_profile = c.profile;
  o.interface_allowlist = split_list(c.interfaces);
  o.initial_peers = split_list(c.initial_peers);
  o.loopback_only = c.loopback_only;
  return o;
}

}  // namespace qdslam::server
