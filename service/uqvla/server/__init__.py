"""The inference service: one batching engine behind thin HTTP (FastAPI) and gRPC front ends.

Layers, each in its own module: settings (parsed once) -> errors (one table) -> models
(ensemble versions, atomic reload) -> engine (dynamic batching, off-loop compute) -> store
(SQLite) -> services (the operations both transports share) -> http_app / grpc_server
(convert, await, convert) -> launch (both servers on one event loop).
"""
