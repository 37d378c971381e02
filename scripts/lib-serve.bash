# Sourced by scripts/test-openpi-client and scripts/test-libero: starts a policy server from a
# command and waits for it to say where it listens.
#
#   start_server LOG COMMAND...   sets server_pid and server_url (ws://HOST:PORT from the first
#                                 stdout line, "... listening on ws://HOST:PORT"); its stderr goes
#                                 to ours, prefixed "server: "
#   stop_server                   ends it (the one process start_server started), if still running

server_pid=""
server_url=""

start_server() {
    local out="$1"
    shift
    "$@" >"$out" 2> >(sed 's/^/server: /' >&2) &
    server_pid=$!
    local _
    for _ in $(seq 1 600); do
        server_url="$(head -n 1 "$out" | sed -n 's/.*listening on \(ws:\/\/[^ ]*\).*/\1/p')"
        [[ -n "$server_url" ]] && return 0
        if ! kill -0 "$server_pid" 2>/dev/null; then
            echo "the server exited before saying where it listens: $*" >&2
            return 1
        fi
        sleep 0.1
    done
    echo "the server printed no 'listening on ws://HOST:PORT' line in 60 s: $*" >&2
    return 1
}

stop_server() {
    if [[ -n "$server_pid" ]] && kill -0 "$server_pid" 2>/dev/null; then
        kill "$server_pid" 2>/dev/null || true
        wait "$server_pid" 2>/dev/null || true
    fi
}
