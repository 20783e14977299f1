// File: server/console/console_internal.h
//
// What console.cc (start, auth, routing) and console_api.cc (the JSON
// endpoints) share. Not part of the console's interface.
#ifndef MTMARL_SERVER_CONSOLE_CONSOLE_INTERNAL_H_
#define MTMARL_SERVER_CONSOLE_CONSOLE_INTERNAL_H_

#include <memory>
#include <string>
#include <vector>

#include "server/console/console.h"

struct mg_connection;
class CivetHandler;

namespace mtmarl::console {

struct ConsoleServer::Impl {
  Impl(const ConsoleConfig& config, store::Store* store);
  ~Impl();
  // Whether the request carries the token (header) or a session cookie.
  bool Authorized(mg_connection* conn) const;
  void Route(mg_connection* conn, bool post);
  void Login(mg_connection* conn, bool post);
  void ServeAsset(mg_connection* conn, const std::string& name);
  // /api/<what> (console_api.cc).
  void Api(mg_connection* conn, const std::string& what);

  const ConsoleConfig config;
  store::Store* const store;
  // Session cookie values that are valid (one per configured token).
  std::vector<std::string> sessions;
  std::unique_ptr<CivetHandler> router;
  bool tls = false;  // served through TlsFront (cookies get Secure)
};

// Writes a whole response with the console's security headers;
// `extra_headers` are complete "Name: value\r\n" lines.
void Send(mg_connection* conn, int status, const std::string& content_type,
          const std::string& body, const std::string& extra_headers = "");
// {"error": message} with `status`.
void SendJsonError(mg_connection* conn, int status, const std::string& message);

}  // namespace mtmarl::console

#endif  // MTMARL_SERVER_CONSOLE_CONSOLE_INTERNAL_H_
