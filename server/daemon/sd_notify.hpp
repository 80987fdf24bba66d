// systemd readiness notification (Type=notify) without libsystemd: one datagram to the unix
// socket named by $NOTIFY_SOCKET ("@name" = abstract namespace), e.g. "READY=1" or "STOPPING=1".
#pragma once

#include <string>

namespace qdslam::server {

// False when $NOTIFY_SOCKET is unset (not started by systemd) or the datagram could not be sent.
bool sd_notify(const std::string& state);

}  // namespace qdslam::server
