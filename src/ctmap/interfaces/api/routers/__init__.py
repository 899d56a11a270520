"""The endpoints of the REST API, one :class:`fastapi.APIRouter` per area: ``twin`` (read-only facts and
maps), ``routes`` (planning), ``ask`` (route requests in words) and ``live`` (live updates, versions)."""
